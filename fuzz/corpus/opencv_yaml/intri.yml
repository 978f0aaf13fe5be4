%YAML:1.0
---
names: [ "cam0", 'cam1' ]
K_cam0: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 50., 0., 32., 0., 50.,
       24., 0., 0., 1. ]
dist_cam0: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0.1, 0.01, 0, 0, 0 ]
H_cam0: 48
list:
   - a
   - "b c"
