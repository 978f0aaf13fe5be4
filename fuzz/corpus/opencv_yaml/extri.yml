%YAML:1.0
R_cam0: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ 0.1, 0.2, 0.3 ]
Rot_cam1: !!opencv-matrix { rows: 3, cols: 3, dt: d, data: [ 1, 0, 0, 0, 1, 0, 0, 0, 1 ] }
T_cam0: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ 0, 0, 1 ]
