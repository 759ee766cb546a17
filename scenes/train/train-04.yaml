# Training scene: mixed surfaces (textureless walls).
name: train-04
source:
  synthetic:
    seed: 104
    frames: 600
    noise: kinect
    room:
      width_m: 5.5
      length_m: 4.5
      height_m: 2.7
      furniture_min: 12
      furniture_max: 16
      walls: textureless
      floor: textured
      furniture: textured
    trajectory:
      loops: 1.1
output: ../../out/train-04
