%YAML:1.0
# The report's 9-DOF experiment model (Sec. 6): index and middle fingers, three planar flexions each, palm translation only (rotation fixed).
# Format: docs/model-format.md. Millimetres and degrees. Palm frame: origin at
# the wrist, +y toward the middle finger, +z out of the palm (the side fingers
# bend to), +x toward the thumb (right hand). Each link extends along its +y;
# its template lies on its x-y plane (`template: axial`: turned about +y to face
# the camera, docs/model-format.md). Mirror with --hand left.
name: two-finger
hand: right
palm:
  rotation: fixed
  translation: free
  default_rotation_deg: [135, 0, 0]
  default_translation_mm: [0, 40, 380]
links:
  - name: palm
    chain: palm
    length: 92
    width: [64, 82]
    thickness: 26
    boundary: [-30, 0, 30, 0, 40, 45, 38, 86, 16, 92, -4, 95, -22, 91, -40, 80, -40, 40]
    keypoints:
      - {name: wrist, at: [0, 0, 0]}
  - name: index_proximal
    parent: palm
    template: axial
    template_tilt: 0.8
    chain: index
    anchor: [25, 90, 0]
    rest_rpy_deg: [0, 0, -4]
    joints:
      - {name: index_mcp, axis: [1, 0, 0], min_deg: -10, max_deg: 90}
    length: 43
    width: [19, 17]
    thickness: 16.1
    keypoints:
      - {name: index_finger_mcp, at: [0, 0, 0]}
  - name: index_middle
    parent: index_proximal
    template: axial
    template_tilt: 0.8
    chain: index
    anchor: [0, 43, 0]
    joints:
      - {name: index_pip, axis: [1, 0, 0], min_deg: 0, max_deg: 110}
    length: 25
    width: [17, 15]
    thickness: 14.4
    keypoints:
      - {name: index_finger_pip, at: [0, 0, 0]}
  - name: index_distal
    parent: index_middle
    template: axial
    template_tilt: 0.8
    chain: index
    anchor: [0, 25, 0]
    joints:
      - {name: index_dip, axis: [1, 0, 0], min_deg: 0, max_deg: 80}
    length: 19
    width: [15, 13]
    thickness: 12.8
    keypoints:
      - {name: index_finger_dip, at: [0, 0, 0]}
      - {name: index_finger_tip, at: [0, 19, 0]}
  - name: middle_proximal
    parent: palm
    template: axial
    template_tilt: 0.8
    chain: middle
    anchor: [5, 95, 0]
    rest_rpy_deg: [0, 0, 0]
    joints:
      - {name: middle_mcp, axis: [1, 0, 0], min_deg: -10, max_deg: 90}
    length: 47
    width: [19, 17]
    thickness: 16.1
    keypoints:
      - {name: middle_finger_mcp, at: [0, 0, 0]}
  - name: middle_middle
    parent: middle_proximal
    template: axial
    template_tilt: 0.8
    chain: middle
    anchor: [0, 47, 0]
    joints:
      - {name: middle_pip, axis: [1, 0, 0], min_deg: 0, max_deg: 110}
    length: 29
    width: [17, 15]
    thickness: 14.4
    keypoints:
      - {name: middle_finger_pip, at: [0, 0, 0]}
  - name: middle_distal
    parent: middle_middle
    template: axial
    template_tilt: 0.8
    chain: middle
    anchor: [0, 29, 0]
    joints:
      - {name: middle_dip, axis: [1, 0, 0], min_deg: 0, max_deg: 80}
    length: 20
    width: [15, 13]
    thickness: 12.8
    keypoints:
      - {name: middle_finger_dip, at: [0, 0, 0]}
      - {name: middle_finger_tip, at: [0, 20, 0]}

# Soft anatomical couplings (the tracker's prior, --coupling): a finger's DIP
# flexes with its PIP (DIP ~ 2/3 PIP in natural motion; few people can flex the
# DIP alone). sigma_deg is how far the DIP may stray before the prior costs as
# much as the image's evidence for 0.1 rad.
couplings:
  - {joint: index_dip, follows: index_pip, ratio: 0.67, sigma_deg: 15}
  - {joint: middle_dip, follows: middle_pip, ratio: 0.67, sigma_deg: 15}
