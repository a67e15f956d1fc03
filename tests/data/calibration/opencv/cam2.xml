<?xml version="1.0"?>
<opencv_storage>
<image_width>320</image_width>
<image_height>240</image_height>
<camera_matrix type_id="opencv-matrix">
  <rows>3</rows>
  <cols>3</cols>
  <dt>d</dt>
  <data>
    1605.1956984380943 0. 153.78008194624132 0. 1605.1956984380943
    115.03760897054033 0. 0. 1.</data></camera_matrix>
<distortion_coefficients type_id="opencv-matrix">
  <rows>1</rows>
  <cols>5</cols>
  <dt>d</dt>
  <data>
    -0.050184069747365959 0.022123227193736661 -0.00018255954821997056
    1.4533171483915451e-05 0.</data></distortion_coefficients>
<R type_id="opencv-matrix">
  <rows>3</rows>
  <cols>3</cols>
  <dt>d</dt>
  <data>
    -0.9948481960715857 -0.10137586879091041 2.5465740627339528e-15
    -0.084232218993973082 0.82660964701663731 -0.55643636180823086
    0.056409219605160682 -0.55356971077355488 -0.83089023057057265</data></R>
<T type_id="opencv-matrix">
  <rows>3</rows>
  <cols>1</cols>
  <dt>d</dt>
  <data>
    1.9986183291506205e-15 -1.1128727236164613 240.44635002719397</data></T>
</opencv_storage>
