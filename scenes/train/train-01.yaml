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
    trajectory:              # a wide loop: cameras >= 1 m apart still share views (match mining)
      loops: 1.0
      radius_fraction: 0.6
      look_around_deg: 30
output: ../../out/train-01
