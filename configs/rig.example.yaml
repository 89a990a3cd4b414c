# Template for a real rig. Copy it, edit it, then run:
#   scanner check --rig my-rig.yaml      # validates the file, opens and closes each device
#   scanner capture --rig my-rig.yaml --out scans/first
# Units: mm, degrees in fields named *_deg. Unknown fields are errors (typos are caught).
name: my-desk-scanner

camera:
  kind: opencv                  # OpenCV VideoCapture (V4L2 on Linux)
  device: 0                     # index, /dev/video path, or USB "vendor:product[:serial]"
  size_wh: [1280, 1024]
  pixel_format: GREY            # MJPG, YUYV or GREY
  exposure_us: 20000            # manual exposure; omit to keep the device's setting
  gain: 0
  fps: 30

projector:
  kind: moderngl                # fullscreen OpenGL window on the projector's monitor
  monitor: 1                    # index or name, as 'scanner devices' lists them
  size_wh: [1280, 800]          # the projector's native resolution
  fullscreen: true              # false: an ordinary window, for a single-monitor desk
  vsync: true
  gamma_compensation: true      # patterns pre-compensated for the measured projector gamma

turntable:                      # optional: remove this section for a fixed object
  kind: serial
  port: /dev/ttyUSB0            # any pyserial URL works too
  baudrate: 115200
  reply_timeout_s: 2.0

# Path to the file written by 'scanner calibrate' (relative to this file), or an inline
# mapping with camera, projector, proj_from_cam (and turntable) sections.
calibration:
  camera: {size_wh: [1280, 1024], fx: 2400.0, fy: 2400.0, cx: 640.0, cy: 512.0,
           dist: [0.0, 0.0, 0.0, 0.0, 0.0]}
  projector: {size_wh: [1280, 800], fx: 1500.0, fy: 1500.0, cx: 640.0, cy: 780.0,
              dist: [0.0, 0.0, 0.0, 0.0, 0.0]}
  proj_from_cam: {rotvec_deg: [0.0, 17.0, 0.0], translation_mm: [-200.0, -150.0, 60.0]}
  turntable: {point_mm: [0.0, 40.0, 600.0], direction: [0.0, -1.0, 0.0]}
  source: placeholder values - replace with your calibration

scan:
  codec:
    kind: graycode              # Gray code columns and rows with inverse frames
    shadow_threshold: 15        # min white - black (grey levels) of a lit pixel
    shadow_threshold_rel: 0.5   # and that fraction of its brightest neighbour's
    bit_threshold: 5            # min |pattern - inverse| (grey levels) of a reliable bit
    bit_threshold_rel: 0.08     # ... or that fraction of white - black, if larger
    rule: robust                # robust (default) or opencv (reject any unreliable bit)
  triangulation:
    method: ray-ray             # ray-ray (columns and rows) or ray-plane (columns only)
    max_gap_mm: 1.5             # drop points whose camera and projector rays miss by more
    normals: true
  angles_deg: [0, 45, 90, 135, 180, 225, 270, 315]
  timeouts: {show_s: 2.0, frame_s: 5.0, move_s: 60.0}
  save_frames: true
