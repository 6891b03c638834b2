palm: 5
links:
  - name: palm
    length: 80
    width: [70, 80]
