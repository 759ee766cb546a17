# A long synthetic sequence: a building of furnished rooms in a row, walked
# through and back (every room seen twice, minutes apart), 8 000 frames with
# Kinect-style noise: 16 rooms at 500 frames a room. The scale benchmark
# (tools/bench_scale) runs it at 500, 2 000 and 8 000 frames.
name: building
source:
  synthetic:
    seed: 11
    frames: 8000
    noise: kinect
    room:
      width_m: 4.5
      length_m: 4.0
      height_m: 2.6
      furniture_min: 7
      furniture_max: 10
    trajectory:
      radius_fraction: 0.45
    building:
      frames_per_room: 500
output: ../out/building
