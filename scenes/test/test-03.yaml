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
    trajectory:              # two wide laps: fragments revisit places (loop closures for the registration
      loops: 2.0             # benchmark) and cameras >= 1 m apart share views (keypoint matches)
      radius_fraction: 0.6
      look_around_deg: 30
output: ../../out/test-03
