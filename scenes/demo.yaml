# The default demo: a small synthetic living room, 300 frames with Kinect-style
# noise and one loop around the room. `matchfuse run scenes/demo.yaml`
# synthesises it on first use (into out/demo/sequence) and runs the pipeline.
name: demo
source:
  synthetic:
    seed: 1
    frames: 300
    noise: kinect
    room:
      width_m: 4.5
      length_m: 4.0
      height_m: 2.6
      furniture_min: 9
      furniture_max: 12
    trajectory:
      loops: 1.0
output: ../out/demo
