# The scenes the workflow runs (scene files, relative to the working
# directory) and how it divides them.
scenes:
  - scenes/demo.yaml
# The matchfuse binary (default: `matchfuse` on PATH).
matchfuse: target/release/matchfuse
# Candidate pairs registered per matching unit.
pair_batch: 8
# Threads per unit (RAYON_NUM_THREADS of each job).
threads: 1
