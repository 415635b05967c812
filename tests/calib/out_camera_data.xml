<?xml version="1.0"?>
<opencv_storage>
<calibration_time>"Tue May 14 10:15:27 2024"</calibration_time>
<nr_of_frames>3</nr_of_frames>
<image_width>1280</image_width>
<image_height>720</image_height>
<board_width>9</board_width>
<board_height>6</board_height>
<square_size>25.</square_size>
<fix_aspect_ratio>1.</fix_aspect_ratio>
<flags>0</flags>
<fisheye_model>0</fisheye_model>
<camera_matrix type_id="opencv-matrix">
  <rows>3</rows>
  <cols>3</cols>
  <dt>d</dt>
  <data>
    9.1400000000000000e+02 0. 6.3950000000000000e+02 0.
    9.1400000000000000e+02 3.5950000000000000e+02 0. 0. 1.</data></camera_matrix>
<distortion_coefficients type_id="opencv-matrix">
  <rows>8</rows>
  <cols>1</cols>
  <dt>d</dt>
  <data>
    -1.8000000000000000e-01 3.0000000000000000e-02 0. 0. 0.
    1.0000000000000000e-02 0. 0.</data></distortion_coefficients>
<rvec type_id="opencv-matrix">
  <rows>3</rows>
  <cols>1</cols>
  <dt>d</dt>
  <data>
    1.3298141309 1.3298141309 -1.1265215728</data></rvec>
<tvec type_id="opencv-matrix">
  <rows>3</rows>
  <cols>1</cols>
  <dt>d</dt>
  <data>
    0. 9.86393923832e-01 3.205780252454</data></tvec>
<avg_reprojection_error>2.9876543210987654e-01</avg_reprojection_error>
</opencv_storage>
