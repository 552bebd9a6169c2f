#!/bin/sh
# `loam run` and `loam resume` under mpirun (issue 16), as a user runs them: the seepage dam
# (DFSPH, DEM, every coupling term, an emitter) over 2 ranks, checkpointed at 0.05 s and resumed
# to 0.2 s, against a straight run to 0.2 s over 2 ranks: the last frame's CSV must be the same
# bytes, and the VTK frames parallel (a .pvtu and a piece per rank). Usage: mpi-run-check.sh LOAM
set -eu
loam=$1
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
mpi="mpirun --allow-run-as-root --oversubscribe -np 2"
export RAYON_NUM_THREADS=1
$mpi "$loam" --quiet run dam-seepage-erosion --scale 0.125 --until 0.1 --checkpoint-every 0.05 \
    --format csv --format vtk --out "$out/resumed"
$mpi "$loam" --quiet resume "$out/resumed" --until 0.2
$mpi "$loam" --quiet run dam-seepage-erosion --scale 0.125 --until 0.2 --format csv --format vtk --out "$out/straight"
cmp "$out/resumed/frame_00006.csv" "$out/straight/frame_00006.csv"
for f in frame_00006.pvtu frame_00006_piece_0000.vtu frame_00006_piece_0001.vtu rank-checkpoints.json; do
    test -f "$out/resumed/$f" || { echo "mpi_run_resume FAIL: no $f"; exit 1; }
done
echo "mpi_run_resume pass"
