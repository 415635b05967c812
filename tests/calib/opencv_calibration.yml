%YAML:1.0
---
calibration_time: "Tue 14 May 2024 10:12:03 CEST"
nframes: 3
image_width: 1280
image_height: 720
board_width: 9
board_height: 6
square_size: 25.
aspectRatio: 1.
flags: 2
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 9.1212345678901234e+02, 0., 6.4123456789012345e+02, 0.,
       9.1212345678901234e+02, 3.5987654321098765e+02, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -2.4512345678901234e-01, 8.7654321098765432e-02,
       1.2345678901234567e-03, -6.5432109876543210e-04,
       -1.2345678901234567e-02 ]
avg_reprojection_error: 3.1234567890123456e-01
per_view_reprojection_errors: !!opencv-matrix
   rows: 3
   cols: 1
   dt: f
   data: [ 3.01234561e-01, 3.21234565e-01, 3.14567894e-01 ]
# a set of 6-tuples (rotation vector + translation vector) for each view
extrinsic_parameters: !!opencv-matrix
   rows: 3
   cols: 6
   dt: d
   data: [ 1.0e-01, 2.0e-01, 3.0e-02, -1.0e+02, -8.0e+01, 6.0e+02,
       -1.0e-01, 1.5e-01, 2.0e-02, -1.2e+02, -7.0e+01, 6.5e+02,
       5.0e-02, -2.0e-01, 1.0e-02, -9.0e+01, -6.0e+01, 5.5e+02 ]
