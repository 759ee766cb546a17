# Held-out test scene built against geometry: flat textured walls and floor, almost no furniture (geometric matching fails here).
name: test-flatwalls
source:
  synthetic:
    seed: 212
    frames: 600
    noise: kinect
    room:
      width_m: 5.5
      length_m: 4.5
      height_m: 2.7
      furniture_min: 0
      furniture_max: 1
      walls: textured
      floor: textured
      furniture: textured
      door: false
      window: false
      clutter: false
    trajectory:
      loops: 1.0
output: ../../out/test-flatwalls
