# Training scene: medium living room (never used for testing).
name: train-01
source:
  synthetic:
    seed: 101
    frames: 600
    noise: kinect
    room:
      width_m: 5.0
      length_m: 4.0
      height_m: 2.7
      furniture_min: 10
      furniture_max: 14
      walls: textured
      floor: textured
      furniture: textured
    trajectory:
      loops: 1.0
output: ../../out/train-01
