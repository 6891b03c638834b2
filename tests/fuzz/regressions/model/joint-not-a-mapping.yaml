links:
  - name: palm
    length: 80
    width: [70, 80]
  - name: f
    parent: palm
    length: 40
    width: [18, 16]
    joints: [5]
