# driftnav region: a 6 x 7 km piece of the Delta network (delta.yaml, docs/delta.md) at Rio Vista,
# for quick runs and the tiled solver's check against one whole solve: the Sacramento from Walnut
# Grove (past Ida Island) and Steamboat Slough joining above Rio Vista, down to the reach by
# Brannan Island. Same layers (delta.gpkg); 3.7 km² of water (about 9 300 cells at 20 m).
# Sections: python -m tasks.ingest.data.make_delta --openings 614000 4222000 620000 4229000
region_id: delta_north
name: "Delta network, Rio Vista piece (Sacramento and Steamboat Slough)"
crs: EPSG:32610
layers_path: delta.gpkg
water_layer: water
obstacle_layers: [R1]
lane_layers: []
resolution_m: 20.0
bounds: [614000.0, 4222000.0, 620000.0, 4229000.0]
timezone: America/Los_Angeles
lanes:
  branches:
    sacramento: [sacramento_east, rio_vista_south]
    steamboat: [steamboat_northeast, rio_vista_south]
  centre_width_m: 40.0
  bank_width_m: 20.0
tide_phases: {count: 12, rule: tide, section: sacramento_east}
forecast: {url: null, format: auto, max_speed_m_s: 5.0, spike_m_s: 2.0}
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
synthetic:
  flow: potential
  # Q_total = the discharge leaving by the south section: the network's (delta.yaml) times the
  # Sacramento's share there (0.8); the split between the Sacramento and Steamboat Slough is
  # an ASSUMPTION (roughly by their widths), not a measured one.
  river_discharge_m3s: 480.0
  m2: {amplitude_m3s: 640.0, phase_deg: 40.0}
  s2: {amplitude_m3s: 160.0, phase_deg: 110.0}
  depth_m: 8.0
  model_resolution_m: 20.0
  sections:
    sacramento_east: {at: [620000.0, 4225381.4], width_m: 297.5, outflow_share: -0.62}
    steamboat_northeast: {at: [620000.0, 4228221.8], width_m: 181.7, outflow_share: -0.38}
    rio_vista_south: {at: [615007.9, 4222000.0], width_m: 227.3, outflow_share: 1.0}
