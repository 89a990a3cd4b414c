# Two-camera stereo on the default simulated rig: the default camera ("left") and a
# second camera ("right") placed symmetrically to it about the projector (its mirror
# image in the plane through the projector's optical axis and its y axis), both looking
# at the VDI/VDE 2634 validation scene. The cameras are matched through the projector's
# Gray codes and their rays intersected: the projector needs no calibration
# (docs/stereo.md). Reference camera (left) coordinates, mm.
name: sim-desk-stereo

cameras:
  left:
    kind: sim
    lens:
      size_wh: [1280, 1024]
      fx: 1800.0
      fy: 1800.0
      cx: 644.2
      cy: 508.7
      dist: [-0.1, 0.05, 0.0008, -0.0005, 0.0]
    blur_sigma_px: 0.7
    read_noise_dn: 1.5
    full_well_e: 10000
    white_level_dn: 230
    exposure_us: 16667
    reference_distance_mm: 650
    supersampling: 2
    seed: 1
  right:
    kind: sim
    lens:                       # a lens of the same make, its own parameters
      size_wh: [1280, 1024]
      fx: 1806.0
      fy: 1805.0
      cx: 636.9
      cy: 513.4
      dist: [-0.095, 0.045, -0.0006, 0.0004, 0.0]
    world_from_camera:          # the left camera mirrored about the projector: 383 mm baseline
      rotvec_deg: [0.0, -34.2, 0.0]
      translation_mm: [365.416, 0.0, 112.417]
    blur_sigma_px: 0.7
    read_noise_dn: 1.5
    full_well_e: 10000
    white_level_dn: 230
    exposure_us: 16667
    reference_distance_mm: 650
    supersampling: 2
    seed: 2

projector:
  kind: sim
  lens:
    size_wh: [1280, 800]
    fx: 1500.0
    fy: 1500.0
    cx: 641.0
    cy: 780.0
    dist: [0.02, -0.01, 0.0005, 0.0003, 0.0]
  world_from_projector:
    rotvec_deg: [0.0, -17.1, 0.0]
    translation_mm: [200.0, 150.0, 0.0]
  gamma: 2.2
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
    max_gap_mm: 1.5             # camera ray to camera ray
  angles_deg: [0]

scene: scenes/vdi2634.yaml
