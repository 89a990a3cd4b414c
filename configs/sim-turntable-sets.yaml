# sim-turntable.yaml with a realistic table and a second set of views: the table's
# angles are off by backlash and a random error per move, the object is scanned upright
# from 8 sides, then turned over (the sim's hand: scene.set_poses) and scanned from 8
# sides again, and the `register` stage aligns every view (ICP, Pulli's global step),
# the two sets to each other by features first. Camera coordinates, mm.
name: sim-turntable-sets

camera:
  kind: sim
  lens:                         # true intrinsics of the sim camera
    size_wh: [1280, 1024]
    fx: 1800.0
    fy: 1800.0
    cx: 644.2                   # a few pixels off centre
    cy: 508.7
    dist: [-0.1, 0.05, 0.0008, -0.0005, 0.0]
  blur_sigma_px: 0.7
  read_noise_dn: 1.5
  full_well_e: 10000            # shot noise
  white_level_dn: 230           # grey level of white at the exposure below
  exposure_us: 16667            # one 60 Hz projector refresh
  reference_distance_mm: 650
  supersampling: 2              # 2x2 sub-samples per pixel (anti-aliasing)
  seed: 1

projector:
  kind: sim
  lens:
    size_wh: [1280, 800]
    fx: 1500.0
    fy: 1500.0
    cx: 641.0
    cy: 780.0                   # lens shift: principal point near the bottom edge
    dist: [0.02, -0.01, 0.0005, 0.0003, 0.0]
  world_from_projector:         # 200 mm to the side, below, turned toward the scene
    rotvec_deg: [0.0, -17.1, 0.0]
    translation_mm: [200.0, 150.0, 0.0]
  gamma: 2.2                    # left uncompensated
  black_level: 0.02
  blur_sigma_px: 0.5

turntable:
  kind: sim
  axis:                         # slightly tilted, as real tables are
    point_mm: [5.0, 40.0, 610.0]
    direction: [0.02, -1.0, 0.04]
  speed_deg_s: 90
  angle_error: {backlash_deg: 0.5, random_deg: 0.1, seed: 7}

calibration: sim-truth

scan:
  codec:
    kind: graycode
    edges: true                 # sub-pixel stripe edges: views about 0.055 mm RMS off the true surface, not 0.23
  triangulation:
    method: ray-ray
    max_gap_mm: 1.5
  sets:
    - name: upright
      angles_deg: [0, 45, 90, 135, 180, 225, 270, 315]
    - name: turned-over
      angles_deg: [0, 45, 90, 135, 180, 225, 270, 315]
      prompt: turn the object over (upside down) and put it back in the middle of the table
  stages: [register]
  registration:
    method: pulli
    table_clearance_mm: 8.0     # the table top spans -4..+5 mm about the axis point (it is tilted)

scene:
  ambient: 0.03
  objects:
    - name: blob
      kind: mesh
      path: objects/blob.ply      # made by: python -m sim.meshgen configs/objects/blob.ply
      albedo: 0.75
      on_turntable: true
      pose: {translation_mm: [5.0, -15.0, 610.0]}
    - name: table-top
      kind: box
      size_mm: [170.0, 8.0, 170.0]
      albedo: 0.6
      on_turntable: true
      pose: {translation_mm: [5.0, 44.0, 610.0]}
  set_poses:                      # where the sim's hand puts the object before a set
    turned-over:
      blob: {rotvec_deg: [180.0, 0.0, 0.0], translation_mm: [5.0, -15.0, 610.0]}
