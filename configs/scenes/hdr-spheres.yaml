# A scene for HDR capture, in camera coordinates (mm): on the validation plane of
# vdi2634.yaml, a near-black matte sphere (albedo 0.02) beside a white glossy one
# (albedo 1.0 and a Blinn-Phong lobe). Albedo range 50:1; with the lobe's peak (3 + 1
# at cos = 1) the brightest point reflects 200 times what the dark sphere does. At one
# exposure the dark sphere sits in the read noise while the white one saturates around
# its highlight (where the normal bisects the directions to projector and camera).
ambient: 0.03                 # fraction of projector white
objects:
  - name: sphere-dark
    kind: sphere
    radius_mm: 25.0
    albedo: 0.02
    pose: {translation_mm: [-90.0, 0.0, 600.0]}
  - name: sphere-glossy
    kind: sphere
    radius_mm: 25.0
    albedo: 1.0
    specular: {strength: 3.0, shininess: 60.0}
    pose: {translation_mm: [90.0, 0.0, 600.0]}
  - name: plane
    kind: plane
    size_mm: [500.0, 400.0]
    pose: {translation_mm: [0.0, 0.0, 700.0], rotvec_deg: [0.0, 20.0, 0.0]}
    texture: {kind: noise, low: 0.4, high: 0.9, scale_mm: 40, seed: 7}
