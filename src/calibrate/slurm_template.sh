#!/bin/sh
# demcal's sbatch template: one array task runs one simulation of a calibration point.
#
# demcal gives sbatch --array, --job-name, --output and --cpus-per-task on its command line,
# and --partition, --time and --slurm-extra's arguments when they are set. Copy this file, add
# your site's lines (#SBATCH --account=..., module load ..., a scratch directory), and pass it
# with --slurm-template FILE. Keep the @WORKER@ line: demcal writes there the command that runs
# the task (the demcal binary, `worker`, the batch file and the task's index).
@WORKER@
