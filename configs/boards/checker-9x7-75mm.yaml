# The chessboard of the procam-kamino410 real captures: 9 x 7 inner corners, 75 mm squares.
kind: checkerboard
inner_corners: [9, 7]
square_mm: 75.0
