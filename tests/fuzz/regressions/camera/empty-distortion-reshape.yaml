%YAML:1.0
---
image_width: 1280
image_height: 720
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 910.5, 0., 640.2, 0., 911.0, 359.7, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 8
   cols: 0
   dt: d
   d faortion_coeror: 0.21
