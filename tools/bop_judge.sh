#!/usr/bin/env bash
# Score a BOP results file on a tablesim dataset with the BOP toolkit itself (the outside judge), beside
# `tablesim evaluate --poses` on the same file.
#
#   tools/bop_judge.sh DATASET_DIR RESULTS_CSV SPLIT TOOLKIT_DIR TOOLKIT_PYTHON
#
# DATASET_DIR: a `tablesim generate` output (its bop/ folder is linked as the toolkit dataset `tablesim`);
# RESULTS_CSV: METHOD_tablesim-SPLIT.csv; TOOLKIT_DIR: a checkout of github.com/thodan/bop_toolkit with the
# dataset_params lines of the README ("The BOP toolkit on tablesim data") added, im_size set to the dataset's
# size, and "tablesim": 15 in eval_bop19_pose.py's vsd_deltas; TOOLKIT_PYTHON: a python with the toolkit's
# requirements (numpy<2). Its vispy renderer runs headless with EGL_PLATFORM=surfaceless.
set -euo pipefail
data=$(realpath "$1"); results=$(realpath "$2"); split=$3; toolkit=$(realpath "$4")
py=$(cd "$(dirname "$5")" && pwd)/$(basename "$5")  # not realpath: a venv python is a symlink
work=$(mktemp -d)
mkdir -p "$work/datasets" "$work/results" "$work/eval"
ln -s "$data/bop" "$work/datasets/tablesim"
cp "$results" "$work/results/"
name=$(basename "$results")
start=$SECONDS
(cd "$toolkit" && PATH="$(dirname "$py"):$PATH" PYTHONPATH="$toolkit" BOP_PATH="$work/datasets" \
  BOP_RESULTS_PATH="$work/results" BOP_EVAL_PATH="$work/eval" EGL_PLATFORM=surfaceless \
  python scripts/eval_bop19_pose.py --renderer_type=vispy --result_filenames="$name" \
  --targets_filename="${split}_targets_bop19.json" --num_workers 1 >"$work/toolkit.log" 2>&1) \
  || { tail -20 "$work/toolkit.log"; exit 1; }
echo "BOP toolkit ($((SECONDS - start)) s):"
grep -E -- "- bop19_average_(recall|time)" "$work/toolkit.log" | sed 's/.*- /  /'
here=$(cd "$(dirname "$0")/.." && pwd)
start=$SECONDS
"$here/.venv/bin/tablesim" evaluate --data "$data" --poses "$results" --split "$split" --out "$work/tablesim" --quiet \
  | sed 's/; wrote.*//' >"$work/ours.txt"
echo "tablesim evaluate --poses ($((SECONDS - start)) s):"
sed 's/^/  /' "$work/ours.txt"
rm -rf "$work"
