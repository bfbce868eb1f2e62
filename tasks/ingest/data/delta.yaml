# driftnav region: the Sacramento–San Joaquin Delta's channel network in one region (docs/delta.md):
# the Sacramento below Sutter Slough, Sutter and Steamboat Sloughs, the Rio Vista reach, the lower
# San Joaquin and Mokelumne, Sherman Lake, as California DWR's DETAW subareas give them (the channel
# polygon 92_UNDESIGNATED_AREA, deltacd 0.9.2, MIT licence); derived by make_delta.py (read its
# docstring). Coordinates: UTM 10N (EPSG:32610), metres. 54.8 km² of water in a 31.3 x 32.1 km box.
# A few-km piece of it for quick runs: delta_north.yaml.
region_id: delta
name: "Sacramento-San Joaquin Delta channel network (DETAW channel polygon)"
crs: EPSG:32610
layers_path: delta.gpkg               # relative to this file
water_layer: water
obstacle_layers: [R1]                 # land and the closed Delta Cross Channel gates
lane_layers: []                       # lanes derived from the water (below)
resolution_m: 20.0
bounds: [600200.0, 4208530.0, 631500.0, 4240620.0]   # the water's box: xmin, ymin, xmax, ymax (m)
timezone: America/Los_Angeles
lanes:                                # tasks/ingest/lanes.py: medial-axis lanes between sections
  branches:
    sacramento: [sacramento_north, suisun_west]       # down the Sacramento to Suisun Bay
    san_joaquin: [san_joaquin, suisun_west]           # down the San Joaquin to Suisun Bay
  centre_width_m: 40.0
  bank_width_m: 20.0
tide_phases: {count: 12, rule: tide, section: sacramento_north}
forecast:
  url: null                           # synthetic network forecast (flow: potential below)
  format: auto
  max_speed_m_s: 5.0
  spike_m_s: 2.0
  # The synthetic model grid is 20 m: at finer cells a few water cells of the narrowest sloughs
  # have no wet model point among their four (5 m: 16 of 2.19 M, 2 m: 105 of 13.7 M); they take
  # the nearest wet cell's flow (tasks.ingest.qc.validate_forecast; the tiled ingest the same).
  allow_nan_repair: true
policy:
  a_shore: 0.1
  a_center: 0.6
  b_center: 0.1
  v_center_threshold_s: 8.0
  v_shore_threshold_s: 300.0
  horizon_shore_s: 600.0
  horizon_center_s: 900.0
  accuracy: high
  paper_mode: false
  # The daily and mission flows solve this region in water-only tiles of 128 cells with a 72-cell
  # halo over dask.distributed (docs/tiles.md); drop the key (or `driftnav daily --no-tiled`)
  # for one whole grid. Tiled policies carry no passive drift-time map v_drift: the drifters'
  # default automaton then flies SPEC §6 on them.
  tiles: {tile: 128, halo: 72}
synthetic:                            # REALM stand-in: potential flow on the water cells (tasks/ingest/synthetic.py)
  flow: potential
  # Q_total is the discharge at the west end toward Suisun Bay (positive = ebb, toward the bay):
  # the rivers' net outflow plus the tide there. ASSUMED magnitudes of a dry-season day (a Delta
  # outflow of a few hundred m3/s; a tidal discharge at the west end of about +-1 000 m3/s), not a
  # fit to a gauge. Rigid lid: the tide passes to the inflow ends with the rivers' split.
  river_discharge_m3s: 600.0
  m2: {amplitude_m3s: 800.0, phase_deg: 40.0}
  s2: {amplitude_m3s: 200.0, phase_deg: 110.0}
  depth_m: 8.0                        # ASSUMED mean depth of the channels
  model_resolution_m: 20.0
  # Open sections (make_delta.py prints at and width_m): share of Q_total leaving (+) / entering (-).
  # The inflow split is an ASSUMPTION (the Sacramento carries most of the Delta's inflow; the
  # San Joaquin and the Mokelumne/Cosumnes the rest), not a measured one. Every other channel end
  # of the polygon is closed (no flow), and so is the Delta Cross Channel (its gates).
  sections:
    sacramento_north: {at: [624742.2, 4240620.0], width_m: 175.1, outflow_share: -0.80}
    san_joaquin: {at: [624829.9, 4217503.0], width_m: 250.0, outflow_share: -0.15}
    mokelumne_east: {at: [631500.0, 4219768.7], width_m: 179.3, outflow_share: -0.05}
    suisun_west: {at: [600200.0, 4214063.4], width_m: 653.4, outflow_share: 1.0}
