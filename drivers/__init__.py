"""Drivers for real devices (moderngl projector, OpenCV camera, serial turntable).

The rig factory imports a driver module only when a rig file names its ``kind``.
"""
