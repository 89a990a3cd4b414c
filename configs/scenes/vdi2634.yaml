# The validation scene after VDI/VDE 2634 part 2, in camera coordinates (mm): two matte
# spheres of radius 25 mm, 180 mm apart, and behind them a matte textured plane turned
# 20 degrees about the camera's y axis. configs/artefacts/vdi2634.yaml describes it for
# the calibration wizard's validation step.
ambient: 0.03                 # fraction of projector white
objects:
  - name: sphere-left
    kind: sphere
    radius_mm: 25.0
    albedo: 0.8
    pose: {translation_mm: [-90.0, 0.0, 600.0]}
  - name: sphere-right
    kind: sphere
    radius_mm: 25.0
    albedo: 0.8
    pose: {translation_mm: [90.0, 0.0, 600.0]}
  - name: plane
    kind: plane
    size_mm: [500.0, 400.0]
    pose: {translation_mm: [0.0, 0.0, 700.0], rotvec_deg: [0.0, 20.0, 0.0]}
    texture: {kind: noise, low: 0.4, high: 0.9, scale_mm: 40, seed: 7}
