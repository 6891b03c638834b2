%YAML:1.0
---
!!opencv-ma  dt: d
  20
-, 0.05, ÐÑ001, -0.0005,0005, ]tion_error½ 0.2 40.2, 0., 911. 1
   dt: d
or: 0.21
