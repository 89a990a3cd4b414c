# A ChArUco board for a desktop rig: print it with
#   scanner board configs/boards/charuco-12x9-20mm.yaml --out board.png --dpi 300
# at 100 % scale (no "fit to page") on A4 landscape, glue it flat on a rigid plate and
# measure a square: set square_mm and marker_mm to what you measure.
kind: charuco
squares: [12, 9]
square_mm: 20.0
marker_mm: 15.0
dictionary: DICT_5X5_100
