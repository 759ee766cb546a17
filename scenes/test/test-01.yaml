# Held-out test scene: living room.
name: test-01
source:
  synthetic:
    seed: 201
    frames: 600
    noise: kinect
    room:
      width_m: 5.2
      length_m: 4.2
      height_m: 2.7
      furniture_min: 10
      furniture_max: 14
      walls: textured
      floor: textured
      furniture: textured
    trajectory:              # two wide laps: fragments revisit places (loop closures for the registration
      loops: 2.0             # benchmark) and cameras >= 1 m apart share views (keypoint matches)
      radius_fraction: 0.6
      look_around_deg: 30
output: ../../out/test-01
