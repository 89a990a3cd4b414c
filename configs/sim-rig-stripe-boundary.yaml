# The default simulated rig (configs/sim-rig.yaml: the same devices, calibration and
# VDI/VDE 2634 validation scene) scanned with the 4-frame stripe boundary code of
# Rusinkiewicz, Hall-Holt and Levoy (2002): 113 black and white stripes of 11 projector
# columns, 112 boundaries each told by its on/off history over 4 frames (ghosts allowed,
# never in two frames running), tracked from frame to frame; sub-pixel projector columns
# at the boundaries only, ray-plane triangulation. A colour camera, as the other codes of
# issue 11 (the binary patterns are decoded on its luminance).
# Camera coordinates, mm.
name: sim-desk-stripe-boundary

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
  color: true                   # RGB frames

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
    kind: stripe-boundary
    frames: 4                   # 4 patterns, 112 coded boundaries
    min_step: 12                # grey levels across an edge
    min_contrast: 0.25          # an edge's step over the sum of its two sides
    max_shift_px: 3             # camera pixels a boundary may move between frames
  triangulation:
    method: ray-plane           # columns only
    max_gap_mm: 1.5
  angles_deg: [0]

scene: scenes/vdi2634.yaml        # the VDI/VDE 2634 validation scene
