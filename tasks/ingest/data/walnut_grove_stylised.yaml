# driftnav region: the Sacramento River / Georgiana Slough fork at Walnut Grove, CA.
# STYLISED geometry (straight reaches, constant widths) at the real location (~38.24 N, 121.52 W),
# reproduced by make_walnut_grove_stylised.py; the small test region (the default is the real
# junction, walnut_grove.yaml). Coordinates: UTM 10N (EPSG:32610), metres.
region_id: walnut_grove_stylised
name: "Walnut Grove fork, Sacramento River / Georgiana Slough (stylised geometry)"
crs: EPSG:32610
layers_path: walnut_grove_stylised.gpkg   # relative to this file
water_layer: water
obstacle_layers: [R1]                 # rasterised all_touched (conservative)
lane_layers: [R2, R3, R4, R5, R6]     # rasterised with cell-centre semantics
resolution_m: 10.0
bounds: [629200.0, 4231500.0, 630300.0, 4235500.0]   # xmin, ymin, xmax, ymax (m)
timezone: America/Los_Angeles         # the operational day and schedules only; data are UTC
path_variants:                        # SPEC §5, paper Fig. 4
  west: {t_shore: "R1 | R4 | R5", t_center: "R6 | R3", avoid: "R1"}
  east: {t_shore: "R1 | R2 | R3", t_center: "R6 | R5", avoid: "R1"}
branch_sections: {west: sacramento_downstream, east: georgiana_slough}   # where each variant's branch leaves (experiments' branch outcome)
tide_phases: {count: 12, rule: tide, section: sacramento_upstream}   # phases follow the along-channel flow there (tasks/ingest/tides.py)
forecast: {url: null, format: auto, allow_nan_repair: false}   # url null -> synthetic forecast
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
  river_discharge_m3s: 350.0          # Sacramento above the fork, positive = downstream (south)
  m2: {amplitude_m3s: 800.0, phase_deg: 40.0}    # period 12.4206 h
  s2: {amplitude_m3s: 200.0, phase_deg: 110.0}   # period 12.0 h
  depth_m: 6.0
  model_resolution_m: 10.0
  sections:                           # open sections on the region edge: share of Q_total leaving (+) / entering (-)
    sacramento_upstream: {at: [629500.0, 4235500.0], outflow_share: -1.0}
    sacramento_downstream: {at: [629500.0, 4231500.0], outflow_share: 0.75}
    georgiana_slough: {at: [630080.0, 4231500.0], outflow_share: 0.25}
