# Snakemake profile for a Slurm cluster with a shared file system: every
# unit is one `sbatch` job (cluster-generic executor, from PyPI:
# snakemake-executor-plugin-cluster-generic), polled with `scontrol` by
# workflow/slurm/status (no accounting database needed). Run from the
# repository's root (or point the status command at your copy):
#
#   snakemake -s workflow/Snakefile --configfile workflow/config.yaml --profile workflow/profiles/slurm
executor: cluster-generic
cluster-generic-submit-cmd: "sbatch --parsable --job-name=mf-{rule} --cpus-per-task={threads} --mem={resources.mem_mb} --output=.snakemake/slurm-{rule}-%j.log"
cluster-generic-status-cmd: "workflow/slurm/status"
cluster-generic-cancel-cmd: "scancel"
jobs: 64
latency-wait: 30
max-status-checks-per-second: 5
default-resources:
  mem_mb: 2048
