# Training scene: narrow study.
name: train-03
source:
  synthetic:
    seed: 103
    frames: 600
    noise: kinect
    room:
      width_m: 4.0
      length_m: 3.2
      height_m: 2.5
      furniture_min: 8
      furniture_max: 11
      walls: textured
      floor: textured
      furniture: textured
    trajectory:              # a wide loop: cameras >= 1 m apart still share views (match mining)
      loops: 1.0
      radius_fraction: 0.6
      look_around_deg: 30
output: ../../out/train-03
