%YAML:1.0
# The full hand of the report (Sec. 3.2): palm pose + 4 DOF per finger + 5 for the thumb; 16 bodies, 21 keypoints.
# Format: docs/model-format.md. Millimetres and degrees. Palm frame: origin at
# the wrist, +y toward the middle finger, +z out of the palm (the side fingers
# bend to), +x toward the thumb (right hand). Each link extends along its +y;
# its template lies on its x-y plane (`template: axial`: turned about +y to face
# the camera, docs/model-format.md). Mirror with --hand left.
name: full-hand
hand: right
palm:
  rotation: free
  translation: free
  default_rotation_deg: [180, 0, 0]
  default_translation_mm: [0, 90, 450]
links:
  - name: palm
    chain: palm
    length: 92
    width: [64, 82]
    thickness: 26
    boundary: [-30, 0, 30, 0, 40, 45, 38, 86, 16, 92, -4, 95, -22, 91, -40, 80, -40, 40]
    keypoints:
      - {name: wrist, at: [0, 0, 0]}
  - name: thumb_metacarpal
    parent: palm
    template: axial
    template_tilt: 0.8
    chain: thumb
    anchor: [22, 22, 8]
    rest_y: [0.55, 0.75, 0.35]
    rest_z: [-0.6, 0.1, 0.8]
    joints:
      - {name: thumb_cmc_abd, axis: [0, 0, 1], min_deg: -30, max_deg: 40}
      - {name: thumb_cmc_flex, axis: [1, 0, 0], min_deg: -20, max_deg: 50}
    length: 45
    width: [24, 20]
    thickness: 21
    keypoints:
      - {name: thumb_cmc, at: [0, 0, 0]}
  - name: thumb_proximal
    parent: thumb_metacarpal
    template: axial
    template_tilt: 0.8
    chain: thumb
    anchor: [0, 45, 0]
    joints:
      - {name: thumb_mcp, axis: [1, 0, 0], min_deg: -10, max_deg: 70}
      - {name: thumb_mcp_abd, axis: [0, 0, 1], min_deg: -15, max_deg: 15}
    length: 33
    width: [20, 18]
    thickness: 17
    keypoints:
      - {name: thumb_mcp, at: [0, 0, 0]}
  - name: thumb_distal
    parent: thumb_proximal
    template: axial
    template_tilt: 0.8
    chain: thumb
    anchor: [0, 33, 0]
    joints:
      - {name: thumb_ip, axis: [1, 0, 0], min_deg: -10, max_deg: 80}
    length: 27
    width: [18, 15]
    thickness: 15
    keypoints:
      - {name: thumb_ip, at: [0, 0, 0]}
      - {name: thumb_tip, at: [0, 27, 0]}
  - name: index_proximal
    parent: palm
    template: axial
    template_tilt: 0.8
    chain: index
    anchor: [25, 90, 0]
    rest_rpy_deg: [0, 0, -6]
    joints:
      - {name: index_abd, axis: [0, 0, 1], min_deg: -20, max_deg: 20}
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
      - {name: middle_abd, axis: [0, 0, 1], min_deg: -20, max_deg: 20}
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
  - name: ring_proximal
    parent: palm
    template: axial
    template_tilt: 0.8
    chain: ring
    anchor: [-14, 90, 0]
    rest_rpy_deg: [0, 0, 6]
    joints:
      - {name: ring_abd, axis: [0, 0, 1], min_deg: -20, max_deg: 20}
      - {name: ring_mcp, axis: [1, 0, 0], min_deg: -10, max_deg: 90}
    length: 44
    width: [18, 16]
    thickness: 15.3
    keypoints:
      - {name: ring_finger_mcp, at: [0, 0, 0]}
  - name: ring_middle
    parent: ring_proximal
    template: axial
    template_tilt: 0.8
    chain: ring
    anchor: [0, 44, 0]
    joints:
      - {name: ring_pip, axis: [1, 0, 0], min_deg: 0, max_deg: 110}
    length: 28
    width: [16, 14]
    thickness: 13.6
    keypoints:
      - {name: ring_finger_pip, at: [0, 0, 0]}
  - name: ring_distal
    parent: ring_middle
    template: axial
    template_tilt: 0.8
    chain: ring
    anchor: [0, 28, 0]
    joints:
      - {name: ring_dip, axis: [1, 0, 0], min_deg: 0, max_deg: 80}
    length: 20
    width: [14, 12]
    thickness: 11.9
    keypoints:
      - {name: ring_finger_dip, at: [0, 0, 0]}
      - {name: ring_finger_tip, at: [0, 20, 0]}
  - name: pinky_proximal
    parent: palm
    template: axial
    template_tilt: 0.8
    chain: pinky
    anchor: [-31, 80, 0]
    rest_rpy_deg: [0, 0, 14]
    joints:
      - {name: pinky_abd, axis: [0, 0, 1], min_deg: -20, max_deg: 20}
      - {name: pinky_mcp, axis: [1, 0, 0], min_deg: -10, max_deg: 90}
    length: 35
    width: [16, 14]
    thickness: 13.6
    keypoints:
      - {name: pinky_mcp, at: [0, 0, 0]}
  - name: pinky_middle
    parent: pinky_proximal
    template: axial
    template_tilt: 0.8
    chain: pinky
    anchor: [0, 35, 0]
    joints:
      - {name: pinky_pip, axis: [1, 0, 0], min_deg: 0, max_deg: 110}
    length: 20
    width: [14, 12]
    thickness: 11.9
    keypoints:
      - {name: pinky_pip, at: [0, 0, 0]}
  - name: pinky_distal
    parent: pinky_middle
    template: axial
    template_tilt: 0.8
    chain: pinky
    anchor: [0, 20, 0]
    joints:
      - {name: pinky_dip, axis: [1, 0, 0], min_deg: 0, max_deg: 80}
    length: 18
    width: [12, 11]
    thickness: 10.2
    keypoints:
      - {name: pinky_dip, at: [0, 0, 0]}
      - {name: pinky_tip, at: [0, 18, 0]}

# Soft anatomical couplings (the tracker's prior, --coupling): a finger's DIP
# flexes with its PIP (DIP ~ 2/3 PIP in natural motion; few people can flex the
# DIP alone). sigma_deg is how far the DIP may stray before the prior costs as
# much as the image's evidence for 0.1 rad.
couplings:
  - {joint: index_dip, follows: index_pip, ratio: 0.67, sigma_deg: 15}
  - {joint: middle_dip, follows: middle_pip, ratio: 0.67, sigma_deg: 15}
  - {joint: ring_dip, follows: ring_pip, ratio: 0.67, sigma_deg: 15}
  - {joint: pinky_dip, follows: pinky_pip, ratio: 0.67, sigma_deg: 15}
