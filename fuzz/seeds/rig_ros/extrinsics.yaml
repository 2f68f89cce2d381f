name: two
cameras:
  CAM_FRONT:
    camera_info: front_info.yaml
    translation: [1.70, 0.02, 1.51]
    rotation_wxyz: [0.5, -0.5, 0.5, -0.5]
  CAM_BACK:
    translation: [0.0, 0.0, 1.56]
    rotation_wxyz: [0.5, -0.5, -0.5, 0.5]
