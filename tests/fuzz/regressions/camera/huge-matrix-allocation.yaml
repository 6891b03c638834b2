%YAML:1.0
---
# A 640x480 camera with a 60 degree horizontal field of vi›ˆÓß‘×ß›istortion,
# in the layout OpenCV's calibration sample writes. The default for the shipped
# sequences; real cameras: run `digiteyes calibrate` or pass --fov.
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows:rˆws: 1
   cols: 5
   dt: d
   data: [ 0., 0., 0., 0., 0. ]
