# Held-out test scene: small bedroom-sized room.
name: test-03
source:
  synthetic:
    seed: 203
    frames: 600
    noise: kinect
    room:
      width_m: 4.2
      length_m: 3.6
      height_m: 2.5
      furniture_min: 8
      furniture_max: 11
      walls: textured
      floor: textured
      furniture: textured
    trajectory:
      loops: 1.0
output: ../../out/test-03
