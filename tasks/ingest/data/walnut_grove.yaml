# driftnav region: the Sacramento River / Georgiana Slough fork at Walnut Grove, CA, on the REAL
# channel geometry: the course of the channels from California DWR's DETAW subareas (deltacd 0.9.2,
# MIT licence), widths partly assumed; derived by make_walnut_grove.py (read its docstring).
# The Sacramento from above the (closed) Delta Cross Channel to below the Georgiana Slough junction,
# with the slough's first 1.3 km. Coordinates: UTM 10N (EPSG:32610), metres.
# The stylised fork of earlier releases is walnut_grove_stylised.yaml (a small test region).
region_id: walnut_grove
name: "Walnut Grove fork, Sacramento River / Georgiana Slough (DETAW channel course)"
crs: EPSG:32610
layers_path: walnut_grove.gpkg        # relative to this file
water_layer: water
obstacle_layers: [R1]                 # rasterised all_touched (conservative)
lane_layers: [R2, R3, R4, R5, R6]     # rasterised with cell-centre semantics
resolution_m: 10.0
bounds: [628900.0, 4232300.0, 630700.0, 4235600.0]   # xmin, ymin, xmax, ymax (m)
timezone: America/Los_Angeles         # the operational day and schedules only; data are UTC
path_variants:                        # SPEC §5, paper Fig. 4: west = down the Sacramento, east = Georgiana
  west: {t_shore: "R1 | R4 | R5", t_center: "R6 | R3", avoid: "R1"}
  east: {t_shore: "R1 | R2 | R3", t_center: "R6 | R5", avoid: "R1"}
branch_sections: {west: sacramento_downstream, east: georgiana_slough}   # where each variant's branch leaves (experiments' branch outcome)
tide_phases: {count: 12, rule: tide, section: sacramento_upstream}   # phases follow the along-channel flow there (tasks/ingest/tides.py)
forecast:                             # url null -> synthetic forecast (tasks/ingest/region.py ForecastSettings)
  url: null
  format: auto                        # auto | cf_grid | ugrid | anuga (a driftnav hydro run .sww)
  allow_nan_repair: false             # fill NaN/dry water cells from neighbours (at most max_repair_fraction)
  # Where a model file is silent (SCHISM out2d has no CRS and no units):
  #   crs: EPSG:32610      units: m s-1      variables: {u: depthAverageVelX, v: depthAverageVelY}
  max_speed_m_s: 5.0                  # QARTOD gross range: faster values are model glitches
  spike_m_s: 2.0                      # QARTOD spike against spatial neighbours
  allow_speed_repair: false           # drop flagged values and re-interpolate instead of refusing
  allow_partial_day: false            # build the phases a part-day forecast covers (--allow-partial)
  assimilate: false                   # apply the latest analysis of drifter data (--assimilate)
policy:
  a_shore: 0.1             # worst cross push toward a bank (wind), m/s: danger band ~30 m at 300 s
  a_center: 0.6            # propulsion ā, m/s
  b_center: 0.1            # disturbance b̄, m/s
  v_center_threshold_s: 8.0
  v_shore_threshold_s: 300.0
  horizon_shore_s: 600.0
  horizon_center_s: 900.0
  accuracy: high
  paper_mode: false
synthetic:                            # REALM stand-in (tasks/ingest/synthetic.py)
  river_discharge_m3s: 350.0          # Sacramento above the fork, positive = downstream
  m2: {amplitude_m3s: 800.0, phase_deg: 40.0}    # period 12.4206 h
  s2: {amplitude_m3s: 200.0, phase_deg: 110.0}   # period 12.0 h
  depth_m: 6.0
  model_resolution_m: 10.0
  # Open sections where the channels leave the region (make_walnut_grove.py prints them): share
  # of Q_total leaving (+) / entering (-). The Delta Cross Channel is closed (no section: its
  # water ends at the gates). The Georgiana Slough's 25 % of the Sacramento's flow is an
  # ASSUMPTION for closed gates (the stylised scenario's value), not a measured split.
  sections:
    sacramento_upstream: {at: [629518.0, 4235600.0], outflow_share: -1.0}
    sacramento_downstream: {at: [628900.0, 4233313.1], outflow_share: 0.75}
    georgiana_slough: {at: [629207.8, 4232300.0], outflow_share: 0.25}
hydro:                                # the ANUGA truth model (tasks/ingest/hydro, docs/hydro.md)
  mesh_m: 20.0                        # triangles of at most mesh_m²/2 m² (about 20 m a side)
  friction_n: 0.025                   # Manning n, s m^-1/3
  mean_stage_m: 0.0                   # model datum = mean stage
  # stage at the outflow sections; phases = the synthetic discharge's minus 90° (a standing
  # tide: the ebb flow peaks while the stage falls fastest). ASSUMED amplitudes (Walnut Grove's
  # tidal range is about 0.6-1 m), not a fit to a gauge.
  tide: {m2: {amplitude_m: 0.35, phase_deg: -50.0}, s2: {amplitude_m: 0.10, phase_deg: 20.0}}
  spinup_s: 3600.0                    # from rest, inflow ramped in (half-cosine) over it; not stored
  output_step_s: 600.0
  # Cross sections: depth below mean stage, parabolic from bank_depth_m at the bank to
  # thalweg_depth_m at half_width_m from it (flat beyond). ASSUMED shapes (no survey here): the
  # Sacramento's 8 m thalweg from navigation charts of the reach, rounded, and the Georgiana the
  # same (its depth moves the split little: 7 -> 9 m gave 18 -> 20 %, docs/hydro.md).
  # Channel beyond each outflow section (m) whose Manning head loss raises that outlet's stage:
  # the downstream network sets the split at the fork. CALIBRATED effective lengths (the
  # Georgiana's ~20 km to the Mokelumne off a map; the Sacramento's fitted so that the Georgiana
  # takes the configured 25 %: 26.3 % at 20 m triangles, steady 350 m3/s; docs/hydro.md).
  continuation_m: {sacramento_downstream: 35000.0, georgiana_slough: 20000.0}
  reaches:
    default: {thalweg_depth_m: 8.0, bank_depth_m: 1.5, half_width_m: 75.0}      # Sacramento (and the DCC mouth)
    georgiana:                        # the slough south of the fork
      thalweg_depth_m: 8.0
      bank_depth_m: 1.5
      half_width_m: 27.5
      polygon: [[629100.0, 4232250.0], [630000.0, 4232250.0], [630000.0, 4233340.0], [629660.0, 4233340.0], [629660.0, 4233100.0], [629100.0, 4233100.0]]
