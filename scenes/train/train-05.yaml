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
    trajectory:
      loops: 1.0
output: ../../out/train-05
