# The validation artefact of configs/scenes/vdi2634.yaml (after VDI/VDE 2634 part 2):
# two spheres of known radius and spacing in front of a flat plane.
kind: spheres-and-plane
sphere_radius_mm: 25.0
sphere_spacing_mm: 180.0
spheres: 2
plane: true
