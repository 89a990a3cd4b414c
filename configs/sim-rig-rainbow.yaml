# The default simulated rig (configs/sim-rig.yaml: the same devices, calibration and
# VDI/VDE 2634 validation scene) with a colour sim camera and a projector whose primaries
# cross-talk by 5-8 % (as sim-rig-salvi1998), scanned with the rainbow pattern: white,
# black and one frame whose hue ramps from red to magenta across the projector columns,
# 3 patterns; sub-pixel columns from each pixel's hue, ray-plane triangulation. The codec
# is told the projector's gamma (2.2, uncompensated) and colour mixing. Camera coordinates, mm.
name: sim-desk-rainbow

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
  color: true                   # RGB frames: the code is in the hue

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
  color_mixing:                 # row: camera R, G, B; column: projector primary R, G, B
    - [1.0, 0.06, 0.0]
    - [0.05, 1.0, 0.07]
    - [0.0, 0.08, 1.0]

calibration: sim-truth

scan:
  codec:
    kind: rainbow
    gamma: 2.2                  # the projector's, uncompensated
    color_mixing:               # the projector's, as above
      - [1.0, 0.06, 0.0]
      - [0.05, 1.0, 0.07]
      - [0.0, 0.08, 1.0]
    min_contrast: 10            # white - black per channel, grey levels
    tolerance: 0.25             # the unmixed colour's max off 1 plus its min off 0
    smooth_px: 3                # Gaussian sigma of the ratios before the hue, camera pixels
    edge_px: 6                  # 3x3 neighbours' columns spanning more: a depth edge
  triangulation:
    method: ray-plane           # columns only
    max_gap_mm: 1.5
  angles_deg: [0]

scene: scenes/vdi2634.yaml        # the VDI/VDE 2634 validation scene
