# The default simulated rig (configs/sim-rig.yaml: the same devices, calibration and
# VDI/VDE 2634 validation scene) with a colour sim camera and a projector whose primaries
# cross-talk by 5-8 % (as sim-rig-salvi1998), scanned with colour Gray code: white, black
# and three Gray code bits a frame (red, green, blue), each frame with its inverse, for
# columns and rows: 18 patterns at 1280x800 (plain Gray code: 44); ray-ray triangulation.
# The codec is told the projector's colour mixing. Camera coordinates, mm.
name: sim-desk-colorgray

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
  color: true                   # RGB frames: the bits are in the colours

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
    kind: colorgray
    shadow_threshold: 15        # plain Gray code's settings (configs/sim-rig.yaml)
    bit_threshold: 5
    bit_threshold_rel: 0.08
    rule: robust
    min_contrast: 8             # white - black per channel, grey levels
    color_mixing:               # the projector's, as above
      - [1.0, 0.06, 0.0]
      - [0.05, 1.0, 0.07]
      - [0.0, 0.08, 1.0]
  triangulation:
    method: ray-ray             # columns and rows
    max_gap_mm: 1.5
  angles_deg: [0]

scene: scenes/vdi2634.yaml        # the VDI/VDE 2634 validation scene
