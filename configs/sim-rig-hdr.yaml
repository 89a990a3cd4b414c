# The default sim rig (sim-rig.yaml) looking at an HDR scene: a near-black matte sphere and a
# glossy white one on the validation plane (scenes/hdr-spheres.yaml). Camera coordinates, mm.
# No single exposure holds both: capture each pattern at several exposures (the camera's
# set_exposure between grabs; max_exposure_us bounds the longest).
name: sim-desk-hdr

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
  max_exposure_us: 200000       # 12x that: the dark sphere needs it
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

calibration: sim-truth

scan:
  codec:
    kind: graycode
    shadow_threshold: 15
    bit_threshold: 5
    bit_threshold_rel: 0.08
    rule: robust
  triangulation:
    method: ray-ray
    max_gap_mm: 1.5
  angles_deg: [0]

scene: scenes/hdr-spheres.yaml   # a near-black and a glossy white sphere
