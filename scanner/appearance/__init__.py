"""Appearance of a scan: how its surface reflects the projector's light."""
