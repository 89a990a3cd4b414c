# The two-plane calibration object of Salvi et al. (1998) that the sim provides: two
# faces at right angles, each a 6 x 7 inner-corner chessboard of 25 mm squares.
kind: two-plane
face: {kind: checkerboard, inner_corners: [6, 7], square_mm: 25.0}
margin_mm: 15.0
