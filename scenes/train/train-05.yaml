# Training scene: tall room, sparse furniture.
name: train-05
source:
  synthetic:
    seed: 105
    frames: 600
    noise: kinect
    room:
      width_m: 5.0
      length_m: 5.0
      height_m: 3.2
      furniture_min: 8
      furniture_max: 10
      walls: textured
      floor: textureless
      furniture: textured
    trajectory:              # a wide loop: cameras >= 1 m apart still share views (match mining)
      loops: 1.0
      radius_fraction: 0.6
      look_around_deg: 30
output: ../../out/train-05
