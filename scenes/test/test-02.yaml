# Held-out test scene: office-like room with many pieces.
name: test-02
source:
  synthetic:
    seed: 202
    frames: 700
    noise: kinect
    room:
      width_m: 6.0
      length_m: 4.8
      height_m: 2.8
      furniture_min: 14
      furniture_max: 18
      walls: textured
      floor: textured
      furniture: textured
    trajectory:              # two wide laps: fragments revisit places (loop closures for the registration
      loops: 2.0             # benchmark) and cameras >= 1 m apart share views (keypoint matches)
      radius_fraction: 0.6
      look_around_deg: 30
output: ../../out/test-02
