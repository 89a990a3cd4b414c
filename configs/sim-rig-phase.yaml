# The default simulated rig (configs/sim-rig.yaml: same camera, projector and VDI/VDE 2634
# validation scene) scanned with phase shifting: 16-step fringes of 8 projector pixels for
# columns and rows, unwrapped by a complementary Gray code (51 patterns; docs/codecs.md).
# The projector's gamma stays uncompensated: 5 or more steps cancel its harmonics.
name: sim-desk-phase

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

calibration: sim-truth

scan:
  codec:
    kind: phaseshift
    steps: 16                   # phase steps per period
    unwrap: graycode            # or multifrequency (then periods_px: [16, 17.3, 18.6])
    period_px: 8                # fringe period, projector pixels
    rows: true
    min_modulation: 0.25        # fringe amplitude / mean level
    shadow_threshold: 8         # peak-to-peak fringe, grey levels
  triangulation:
    method: ray-ray
    max_gap_mm: 1.5
  angles_deg: [0]

scene: scenes/vdi2634.yaml        # the VDI/VDE 2634 validation scene
