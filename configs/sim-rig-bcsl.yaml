# The default simulated rig (configs/sim-rig.yaml: the same devices, calibration and
# VDI/VDE 2634 validation scene) with a colour sim camera, scanned with the (b,s)-BCSL
# colour stripe boundary code: 3 colours (red, green, blue) in 2 slides, each with its
# negative, 4 patterns; 37 stripes of 34 projector columns, 36 coded boundaries, sub-pixel
# projector columns at the boundaries only, ray-plane triangulation. Camera coordinates, mm.
name: sim-desk-bcsl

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
  color: true                   # RGB frames: the code is in the colours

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
    kind: bcsl
    colors: 3                   # b: red, green, blue
    slides: 2                   # s: 2 slides and their negatives, 4 patterns
    min_contrast: 4             # |positive - negative| per channel, grey levels
    min_run: 3                  # camera pixels of one stripe code either side of a boundary
    max_gap: 3
  triangulation:
    method: ray-plane           # columns only
    max_gap_mm: 1.5
  angles_deg: [0]

scene: scenes/vdi2634.yaml        # the VDI/VDE 2634 validation scene
