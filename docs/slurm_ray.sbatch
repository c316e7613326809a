#!/bin/bash
# UNTESTED: written for the README's Ray section; no Slurm cluster was available where it was
# written. The Ray part (a head, worker nodes joining it, `fgeqa run --executor ray
# --ray-address`) is what tests/test_ray_cluster.py runs on one machine; the Slurm part is the
# usual pattern of Ray's own Slurm guide. Adjust the #SBATCH lines to your site.
#
# A Ray cluster over the job's nodes and the pipeline on it: the batch script runs on the first
# node, which is the Ray head and the driver; only the driver reads the spec and writes the run
# folder, so the worker nodes need no shared filesystem (they need the environment below).
#
#   sbatch docs/slurm_ray.sbatch manifests/paper_scale.yaml /project/$USER/runs/paper_scale
#
# Resumable: if the job is killed or times out, sbatch it again with the same run folder (which
# must then be on storage the next job's first node can read: home or project space, not /tmp).
#SBATCH --job-name=fgeqa
#SBATCH --nodes=9
#SBATCH --ntasks-per-node=1
#SBATCH --cpus-per-task=32
#SBATCH --exclusive
#SBATCH --time=04:00:00
#SBATCH --output=fgeqa-%j.log
set -euo pipefail

SPEC=${1:?usage: sbatch docs/slurm_ray.sbatch SPEC RUN_DIR}
RUN_DIR=${2:?usage: sbatch docs/slurm_ray.sbatch SPEC RUN_DIR}
PORT=${RAY_PORT:-6379}

# Every node: the same Python environment with the project's dependencies and the same Ray
# (`pip install 'fgeqa[ray]'` from this checkout, or a container image). The project's own code
# is sent to the workers by the driver, so the workers need not have this checkout.
source "${VENV:-$PWD/.venv}/bin/activate"

nodes=($(scontrol show hostnames "$SLURM_JOB_NODELIST"))
head=${nodes[0]}
head_ip=$(srun --nodes=1 --ntasks=1 -w "$head" hostname --ip-address | awk '{print $1}')
address="$head_ip:$PORT"

# The head runs the driver (writing the run folder, publishing): give it few task CPUs.
srun --nodes=1 --ntasks=1 -w "$head" \
    ray start --head --node-ip-address="$head_ip" --port="$PORT" --num-cpus=2 --block &
sleep 20
for node in "${nodes[@]:1}"; do
    srun --nodes=1 --ntasks=1 -w "$node" \
        ray start --address="$address" --num-cpus="$SLURM_CPUS_PER_TASK" --block &
done
sleep 30

# Plan first (no rendering), then run; `fgeqa run` resumes whatever a previous job finished.
python -m pipeline.cli plan "$SPEC" --cores $(( (${#nodes[@]} - 1) * SLURM_CPUS_PER_TASK ))
python -m pipeline.cli run "$SPEC" --executor ray --ray-address "$address" --out "$RUN_DIR" --quiet
python -m pipeline.cli verify "$RUN_DIR"

# The `ray start --block` steps end with the job (Slurm signals its job steps); nothing else to stop.
