# The board the sim's scripted board mover holds up for calibration: 9 x 7 inner
# corners, 30 mm squares (300 x 240 mm printed), on a 340 x 280 mm plate.
kind: checkerboard
inner_corners: [9, 7]
square_mm: 30.0
