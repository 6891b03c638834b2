name: minimal
hand: left
palm: {rotation: fixed, translation: free, default_translation_mm: [0, 0, 500]}
links:
  - name: palm
    length: 80
    width: [70, 80]
    keypoints:
      - {name: wrist, at: [0, 0, 0]}
  - name: index_proximal
    parent: palm
    anchor: [20, 80, 0]
    rest_y: [0, 1, 0]
    rest_z: [0, 0, 1]
    length: 40
    width: [18, 16]
    boundary: [-9, 0, 9, 0, 8, 40, -8, 40]
    joints:
      - {name: index_mcp, axis: [1, 0, 0], min_deg: -10, max_deg: 90, rest_deg: 5}
    keypoints:
      - {name: index_finger_mcp, at: [0, 0, 0]}
      - {name: index_finger_tip, at: [0, 40, 0]}
