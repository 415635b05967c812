%YAML:1.0
---
names:
   - "01"
   - "02"
K_01: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 914., 0., 639.5, 0., 914., 359.5, 0., 0., 1. ]
dist_01: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -0.05, 0.01, 0., 0., 0. ]
K_02: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 920., 0., 640., 0., 920., 360., 0., 0., 1. ]
dist_02: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0., 0., 0., 0., 0. ]
