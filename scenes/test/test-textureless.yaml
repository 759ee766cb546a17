# Held-out test scene built against colour: every surface textureless, rich geometry (colour matching fails here).
name: test-textureless
source:
  synthetic:
    seed: 211
    frames: 600
    noise: kinect
    room:
      width_m: 5.0
      length_m: 4.2
      height_m: 2.7
      furniture_min: 14
      furniture_max: 18
      walls: textureless
      floor: textureless
      furniture: textureless
      clutter: true
    trajectory:
      loops: 1.0
output: ../../out/test-textureless
