"""The simulated rig: exact scenes, a physically honest renderer and sim devices."""
