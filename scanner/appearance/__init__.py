"""Appearance: what a scan knows of the surface besides its shape (albedo, colour
texture, reflectance models) — how it reflects the projector's light."""
