# Training scene: large room, many pieces.
name: train-02
source:
  synthetic:
    seed: 102
    frames: 800
    noise: kinect
    room:
      width_m: 6.5
      length_m: 5.0
      height_m: 2.8
      furniture_min: 14
      furniture_max: 20
      walls: textured
      floor: textured
      furniture: textured
    trajectory:
      loops: 1.3
output: ../../out/train-02
