# sim-turntable.yaml with a glossy object: the blob has a Blinn-Phong lobe (strength 0.25,
# shininess 30), and after the mesh the brdf stage fits its reflectance from the views'
# white and black frames and checks it against the last view, left out of the fit
# (brdf.json, mesh.glb with its material, photometric-error.png). The blob is shaded smooth
# (its vertex normals interpolated): flat, its facets' 2.7-degree steps (0.02 mm deep, far
# below what a scan resolves) put a pattern into the highlight that no fitted model can
# follow (docs/appearance.md). Camera coordinates, mm.
name: sim-turntable-glossy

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

turntable:
  kind: sim
  axis:                         # slightly tilted, as real tables are
    point_mm: [5.0, 40.0, 610.0]
    direction: [0.02, -1.0, 0.04]
  speed_deg_s: 90

calibration: sim-truth

scan:
  codec:
    kind: graycode
  triangulation:
    method: ray-ray
    max_gap_mm: 1.5
  angles_deg: [0, 45, 90, 135, 180, 225, 270, 315]
  stages: [mesh, brdf]          # after the views: merge, mesh, export (scanner mesh), then
                                # the reflectance and the photometric check (scanner brdf)
  mesh:
    voxel_mm: 0.5
    crop:                       # turntable frame: z along the axis, 0 on the axis at the
      min_mm: [-80, -80, 5.0]   # table top (within 5 mm: the table sits square to the
      max_mm: [80, 80, 200]     # tilted axis' camera, not to the axis); cuts the table away
    method: poisson
    depth: 7                    # octree depth over the object alone: 0.95 mm cells
    formats: [ply, obj, stl]
  brdf:
    holdout_view: 7             # left out of the fit, rendered and compared

scene:
  ambient: 0.03
  objects:
    - name: blob
      kind: mesh
      path: objects/blob.ply      # made by: python -m sim.meshgen configs/objects/blob.ply
      shading: smooth             # lit as the smooth blob its 3.4 mm triangles approximate
      albedo: 0.75
      specular: {strength: 0.25, shininess: 30.0}
      on_turntable: true
      pose: {translation_mm: [5.0, -15.0, 610.0]}
    - name: table-top
      kind: box
      size_mm: [170.0, 8.0, 170.0]
      albedo: 0.6
      on_turntable: true
      pose: {translation_mm: [5.0, 44.0, 610.0]}
