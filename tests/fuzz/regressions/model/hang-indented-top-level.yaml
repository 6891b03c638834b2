 a: 1
xyz
-b
