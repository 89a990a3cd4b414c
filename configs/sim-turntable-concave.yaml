# sim-turntable.yaml (same camera, projector and tilted table) with a concave object: the
# bumpy blob with a deep, steep-walled pocket in its side (configs/objects/dented.ply, made
# by `python -m sim.meshgen configs/objects/dented.ply dented`), whose walls hide its floor
# from the views that look into it obliquely. The table's angles are off by backlash and a
# random error per move (as in the registration tests), the register stage aligns the 8
# views (ICP, Pulli), the mesh stage merges and meshes them. Camera coordinates, mm.
name: sim-turntable-concave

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
  angle_error: {backlash_deg: 0.5, random_deg: 0.1, seed: 3}

calibration: sim-truth

scan:
  codec:
    kind: graycode
    edges: true                 # sub-pixel stripe edges: plain Gray code's views are ~0.23 mm off
  triangulation:
    method: ray-ray
    max_gap_mm: 1.5
  angles_deg: [0, 45, 90, 135, 180, 225, 270, 315]
  stages: [register, mesh]      # after the views: align them (ICP, Pulli), then merge, mesh,
                                # export (scanner register, scanner mesh)
  registration:
    method: pulli
    table_clearance_mm: 8.0     # the table top spans -4..+5 mm about the axis point (it is tilted)
    turntable_model: axis       # the views turn about one fitted axis, one angle each (the object
                                # alone is near round: free 6-dof poses tilt, 0.070 deg worst view)
    max_incidence_deg: 70       # grazing points, what neighbours overlap in, left out of ICP
  mesh:
    voxel_mm: 0.5
    crop:                       # turntable frame: z along the axis, 0 on the axis at the
      min_mm: [-80, -80, 5.0]   # table top (within 5 mm: the table sits square to the
      max_mm: [80, 80, 200]     # tilted axis' camera, not to the axis); cuts the table away
    method: poisson
    depth: 7                    # octree depth over the object alone: 0.95 mm cells
    formats: [ply, obj, stl]

scene:
  ambient: 0.03
  objects:
    - name: dented
      kind: mesh
      path: objects/dented.ply    # made by: python -m sim.meshgen configs/objects/dented.ply dented
      albedo: 0.75
      on_turntable: true
      pose: {translation_mm: [5.0, -15.0, 610.0]}
    - name: table-top
      kind: box
      size_mm: [170.0, 8.0, 170.0]
      albedo: 0.6
      on_turntable: true
      pose: {translation_mm: [5.0, 44.0, 610.0]}
  set_poses:                      # where the sim's hand puts the object when `--plan auto` turns it
    on-its-side:                  # a quarter turn about x: its top faces the camera at angle 0
      dented: {rotvec_deg: [90.0, 0.0, 0.0], translation_mm: [5.0, -1.0, 610.0]}
    upside-down:                  # a half turn about x, resting on the table
      dented: {rotvec_deg: [180.0, 0.0, 0.0], translation_mm: [5.0, -15.0, 610.0]}
