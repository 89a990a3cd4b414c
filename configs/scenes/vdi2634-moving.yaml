# The VDI/VDE 2634 validation scene (scenes/vdi2634.yaml) with its right sphere moving:
# 100 mm/s to the left at 600 mm (camera coordinates, mm; the sim clock starts at 0).
# A single-shot codec sees it in one frame; Gray code's 44 frames at 60 Hz (0.73 s) see
# it travel 73 mm, more than its diameter (docs/codecs.md, "Moving scenes").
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
    motion: {velocity_mm_s: [-100.0, 0.0, 0.0]}
  - name: plane
    kind: plane
    size_mm: [500.0, 400.0]
    pose: {translation_mm: [0.0, 0.0, 700.0], rotvec_deg: [0.0, 20.0, 0.0]}
    texture: {kind: noise, low: 0.4, high: 0.9, scale_mm: 40, seed: 7}
