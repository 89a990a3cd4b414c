# A ChArUco board for the sim's scripted board mover: 10 x 8 squares of 30 mm (9 x 7
# inner corners, 300 x 240 mm printed), 22 mm ArUco markers from DICT_5X5_100. Every
# corner is identified, so a board partly out of view still calibrates.
kind: charuco
squares: [10, 8]
square_mm: 30.0
marker_mm: 22.0
dictionary: DICT_5X5_100
