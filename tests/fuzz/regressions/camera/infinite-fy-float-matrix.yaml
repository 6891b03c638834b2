image_width: 320
image_height: 240
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: f
   data: [ 277.1, 0., 159.5, 0., 277.1e3081, 119.5, 0., 0., 1. ]
