%YAML:1.0
# A planar two-link arm on a base plate: the mechanism of the report's Fig. 12, for
# `digiteyes metagraph --model data/models/two-link.yaml --links link1,link2`.
# Format: docs/model-format.md. Millimetres and degrees. Both joints turn about
# the links' x axes, so the arm moves in the base's y-z plane; each template
# lies in its link's x-y plane (a strip across that plane). The fixed view has
# the camera about 15 degrees out of the joint plane, looking at the arm from
# the side, so every quadrant of Eq. 4 is reached as the joints turn.
name: two-link
hand: right
palm:
  rotation: fixed
  translation: fixed
  default_rotation_deg: [154.231, -13.5663, 96.4607]
  default_translation_mm: [-60, -15, 420]
links:
  - name: base
    chain: base
    length: 40
    width: [30, 30]
  - name: link1
    parent: base
    chain: arm
    anchor: [0, 40, 0]
    joints:
      - {name: theta1, axis: [1, 0, 0], min_deg: -170, max_deg: 170}
    length: 60
    width: [20, 18]
  - name: link2
    parent: link1
    chain: arm
    anchor: [0, 60, 0]
    joints:
      - {name: theta2, axis: [1, 0, 0], min_deg: -165, max_deg: 165}
    length: 50
    width: [18, 16]
