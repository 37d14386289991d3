#!/usr/bin/env bash
# How rfdnet/weights/rfdnet-synth.safetensors (sha256 537c244e...) was trained: every stage, in the
# order it ran, on 2 CPU cores (11.55 h of training, 2.2 h more for the two oracle runs).
# Run from anywhere; it works in the repository root and writes data/ and runs/ there.
# The YAML files beside this script are the stage configs, one level above configs/cpu-small.yaml.
#
# Three steps are not automatic:
#   - the first detection run was stopped by hand after epoch 179 of 240 (see detection.yaml);
#   - the evaluations of the weights between stages are left out (only the last one is here);
#   - the original runs wrote each intermediate shipped file over rfdnet/weights/; here they stay
#     in runs/, and the last one is runs/rfdnet-synth.safetensors.
# Run records (config.yaml, metrics.jsonl, curves.png) of every run below:
#   git show 874ea24:checkpoints/<run>/metrics.jsonl    (<run> = the --out folder's name)
set -euo pipefail
cd "$(dirname "$0")/../.."
R=recipes/rfdnet-synth

# --- Data -----------------------------------------------------------------------------------------
# synth200: 200 procedural rooms (seed 0): detection.yaml, completion.yaml.
rfdnet synth --out data/synth200 --scenes 200 --seed 0 --workers 2
# The CAD library (Debian package sweethome3d-furniture): the furniture of the mixed rooms.
rfdnet shapes import --source sweethome3d --catalog /usr/share/sweethome3d/furniture/BlendSwap-CC-0.sh3f \
    /usr/share/sweethome3d/furniture/BlendSwap-CC-BY.sh3f --max-distractors 40 --out data/cad_lib
# mixed150 (seed 1): joint.yaml trains on its training split; its 15 test rooms score the weights.
rfdnet synth --out data/mixed150 --scenes 150 --seed 1 --shape-library data/cad_lib --cad-fraction 0.5 --workers 1
# mixed600 (seed 2, 480 training rooms): every stage from detection-mixed600.yaml to refine-short.yaml,
# the two oracle runs, and the validation rooms of every test-time choice.
rfdnet synth --out data/mixed600 --scenes 600 --seed 2 --shape-library data/cad_lib --cad-fraction 0.5 --workers 2
# mixed1500 (seed 3, 1440 training rooms): completion-mixed1500.yaml.
rfdnet synth --out data/mixed1500 --scenes 1500 --seed 3 --shape-library data/cad_lib --cad-fraction 0.5 \
    --workers 2 --split-fractions 0.96,0.02,0.02
# mixed3000 (seed 4, 2940 training rooms): completion-mixed3000.yaml.
rfdnet synth --out data/mixed3000 --scenes 3000 --seed 4 --shape-library data/cad_lib --cad-fraction 0.5 \
    --workers 2 --split-fractions 0.98,0.01,0.01

# --- The first model: detection, completion, joint (synth200, mixed150) ----------------------------
rfdnet train --config $R/detection.yaml --stage detection --data data/synth200 --out runs/det-small-240 --device cpu   # stop it after epoch 179
rfdnet train --config $R/completion.yaml --stage completion --init runs/det-small-240/best.pt --data data/synth200 --out runs/completion-small --device cpu
rfdnet train --config $R/joint.yaml --stage joint --init runs/completion-small/last.pt --data data/mixed150 --out runs/joint-small --device cpu
rfdnet export-weights runs/joint-small/last.pt --out runs/joint-small.safetensors

# --- The detector on mixed600, then at 40K points; the shape branch re-fitted to each -------------
rfdnet train --config $R/detection-mixed600.yaml --stage detection --init runs/det-small-240/last.pt --data data/mixed600 --out runs/det-ft600 --device cpu
rfdnet train --config $R/completion-refit.yaml --stage completion --init runs/joint-small.safetensors --init-detector runs/det-ft600/best.pt --data data/mixed600 --out runs/completion-ft600 --device cpu
rfdnet export-weights runs/completion-ft600/last.pt --out runs/completion-ft600.safetensors
rfdnet train --config $R/detection-40k.yaml --stage detection --init runs/det-ft600/best.pt --data data/mixed600 --out runs/det-40k --device cpu
rfdnet train --config $R/completion-refit-40k.yaml --stage completion --init runs/completion-ft600.safetensors --init-detector runs/det-40k/best.pt --data data/mixed600 --out runs/completion-40k --device cpu
rfdnet train --config $R/joint-40k.yaml --stage joint --init runs/completion-40k/last.pt --data data/mixed600 --out runs/joint-40k --device cpu
rfdnet export-weights runs/joint-40k/last.pt --out runs/joint-40k.safetensors
# Iso-levels per class on 20 validation rooms (test-time only; later exports set their own).
rfdnet tune mesh-threshold --weights runs/joint-40k.safetensors --data data/mixed600 --split val --max-scenes 20 --resolution 64 --thresholds 0.5,0.6,0.7,0.8 --out runs/tune-joint-40k.md
rfdnet export-weights runs/joint-40k/last.pt --out runs/joint-40k-tc.safetensors --mesh-threshold 0.7 --class-mesh-thresholds 0.8,0.7,0.5,0.6,0.6,0.5,0.7,0.6

# --- The box refiner (not in the paper) ----------------------------------------------------------
rfdnet train --config $R/refine.yaml --stage refine --init runs/joint-40k-tc.safetensors --data data/mixed600 --out runs/refine-40k --device cpu
# Here the original run's last.pt was edited by hand (torch.load / torch.save) to set its
# checkpoint['stages'] to [detection, joint, refine]: that run predates the trainer recording a
# refine run's stages. The trainer now records them itself (a run started with --init keeps its
# start's stages and adds its own), so nothing is needed; the stages are metadata only.
rfdnet export-weights runs/refine-40k/last.pt --out runs/refine-40k.safetensors
rfdnet train --config $R/refine-more.yaml --stage refine --init runs/refine-40k.safetensors --data data/mixed600 --out runs/refine-40k-more --device cpu
rfdnet export-weights runs/refine-40k-more/last.pt --out runs/refine-40k-more.safetensors
rfdnet tune mesh-threshold --weights runs/refine-40k-more.safetensors --data data/mixed600 --split val --max-scenes 20 --resolution 64 --thresholds 0.4,0.5,0.6,0.65,0.7,0.75,0.8,0.85,0.9 --out runs/tune-refine-40k-more.md
rfdnet export-weights runs/refine-40k-more/last.pt --out runs/refine-40k-more-tc.safetensors --mesh-threshold 0.65 --class-mesh-thresholds 0.85,0.65,0.4,0.6,0.65,0.5,0.65,0.65

# --- The first oracle-initialised shape branch (6000-step oracle) --------------------------------
# Encoder and decoder trained on ground-truth objects' scan points in a perturbed box frame (26.8 min).
python tools/decoder_capacity.py --data data/mixed600 --runs jittered:128 --steps 6000 --eval-every 1000 --lr-step 1500 --save runs/oracle-jittered.pt --out runs/decoder_capacity_jittered.md
python tools/oracle_shape_init.py --weights runs/refine-40k-more-tc.safetensors --oracle runs/oracle-jittered.pt --out runs/oracle-init.safetensors
rfdnet train --config $R/completion-oracle.yaml --stage completion --init runs/oracle-init.safetensors --data data/mixed600 --out runs/completion-oracle-init --device cpu
rfdnet export-weights runs/completion-oracle-init/last.pt --out runs/oracle-ft.safetensors
rfdnet train --config $R/refine-short.yaml --stage refine --init runs/oracle-ft.safetensors --data data/mixed600 --out runs/refine-oracle-ft --device cpu
rfdnet export-weights runs/refine-oracle-ft/last.pt --out runs/refine-oracle-ft.safetensors
rfdnet tune mesh-threshold --weights runs/refine-oracle-ft.safetensors --data data/mixed600 --split val --max-scenes 20 --resolution 64 --thresholds 0.4,0.5,0.6,0.65,0.7,0.75,0.8,0.85,0.9 --out runs/tune-refine-oracle-ft.md
rfdnet export-weights runs/refine-oracle-ft/last.pt --out runs/refine-oracle-ft-tc.safetensors --mesh-threshold 0.65 --class-mesh-thresholds 0.9,0.65,0.5,0.6,0.65,0.5,0.7,0.65
rfdnet train --config $R/joint-oracle.yaml --stage joint --init runs/refine-oracle-ft-tc.safetensors --data data/mixed600 --out runs/joint-oracle-ft --device cpu
rfdnet train --config $R/refine-short.yaml --stage refine --init runs/joint-oracle-ft/last.pt --data data/mixed600 --out runs/refine-joint-oracle-ft --device cpu
rfdnet export-weights runs/refine-joint-oracle-ft/last.pt --out runs/refine-joint-oracle-ft.safetensors
rfdnet tune mesh-threshold --weights runs/refine-joint-oracle-ft.safetensors --data data/mixed600 --split val --max-scenes 20 --resolution 64 --thresholds 0.4,0.5,0.6,0.65,0.7,0.75,0.8,0.85,0.9 --out runs/tune-refine-joint-oracle-ft.md
rfdnet export-weights runs/refine-joint-oracle-ft/last.pt --out runs/refine-joint-oracle-ft-tc.safetensors --mesh-threshold 0.65 --class-mesh-thresholds 0.9,0.65,0.6,0.65,0.7,0.5,0.7,0.7

# --- Test-time steps (not in the paper), each chosen on validation rooms; the same tensors ---------
# Mesh fit: 15 iterations of trimmed ICP (chosen on 12 validation rooms by a scratch script).
rfdnet export-weights runs/refine-joint-oracle-ft-tc.safetensors --out runs/refine-joint-oracle-ft-tc-fit.safetensors --mesh-fit-iterations 15
# Scores weighed by mesh agreement: chose 0.04 (docs/results/mesh_score_distance.md).
rfdnet tune score-distance --weights runs/refine-joint-oracle-ft-tc-fit.safetensors --data data/mixed600 --split val --max-scenes 60 --choose-scenes 24 --resolution 64 --scales 0,0.06,0.04,0.03,0.02,0.015,0.01,0.005 --out docs/results/mesh_score_distance.md --force
rfdnet export-weights runs/refine-joint-oracle-ft-tc-fit.safetensors --out runs/refine-joint-oracle-ft-tc-fit-score.safetensors --mesh-score-distance 0.04
# Floor snap: chose 0.1 (docs/results/floor_snap.md).
rfdnet tune floor-snap --weights runs/refine-joint-oracle-ft-tc-fit-score.safetensors --data data/mixed600 --split val --max-scenes 60 --choose-scenes 24 --resolution 64 --distances 0,0.05,0.1,0.2 --out docs/results/floor_snap.md --force
rfdnet export-weights runs/refine-joint-oracle-ft-tc-fit-score.safetensors --out runs/refine-joint-oracle-ft-tc-fit-score-floor.safetensors --floor-snap-distance 0.1

# --- The second oracle-initialised shape branch (18000-step oracle) ------------------------------
python tools/decoder_capacity.py --data data/mixed600 --runs jittered:128 --steps 18000 --eval-every 2000 --lr-step 4500 --save runs/oracle-jittered-long.pt --out runs/decoder_capacity_jittered_long.md   # 105 min
python tools/oracle_shape_init.py --weights runs/refine-joint-oracle-ft-tc-fit-score-floor.safetensors --oracle runs/oracle-jittered-long.pt --out runs/oracle-long-init.safetensors
rfdnet train --config $R/completion-oracle.yaml --stage completion --init runs/oracle-long-init.safetensors --data data/mixed600 --out runs/completion-oracle-long --device cpu
rfdnet export-weights runs/completion-oracle-long/last.pt --out runs/oracle-long-ft.safetensors
rfdnet train --config $R/joint-oracle.yaml --stage joint --init runs/oracle-long-ft.safetensors --data data/mixed600 --out runs/joint-oracle-long --device cpu
rfdnet train --config $R/refine-short.yaml --stage refine --init runs/joint-oracle-long/last.pt --data data/mixed600 --out runs/refine-joint-oracle-long --device cpu
rfdnet export-weights runs/refine-joint-oracle-long/last.pt --out runs/refine-joint-oracle-long.safetensors --mesh-fit-iterations 15 --mesh-score-distance 0.04 --floor-snap-distance 0.1
# The shipped iso-levels: one for all 0.65, per class 0.85,0.7,0.5,0.65,0.7,0.6,0.5,0.65 (docs/results/mesh_threshold.md).
rfdnet tune mesh-threshold --weights runs/refine-joint-oracle-long.safetensors --data data/mixed600 --split val --max-scenes 20 --resolution 64 --thresholds 0.4,0.5,0.6,0.65,0.7,0.75,0.8,0.85,0.9,0.95 --out docs/results/mesh_threshold.md --force

# --- The completion stage on more rooms: mixed1500, then mixed3000 (the shipped weights) ----------
rfdnet train --config $R/completion-mixed1500.yaml --stage completion --init runs/refine-joint-oracle-long/last.pt --data data/mixed1500 --out runs/completion-mixed1500 --device cpu
rfdnet export-weights runs/completion-mixed1500/last.pt --out runs/completion-mixed1500-tc-fit-score-floor.safetensors --mesh-threshold 0.65 --class-mesh-thresholds 0.85,0.7,0.5,0.65,0.7,0.6,0.5,0.65 --mesh-fit-iterations 15 --mesh-score-distance 0.04 --floor-snap-distance 0.1
rfdnet train --config $R/completion-mixed3000.yaml --stage completion --init runs/completion-mixed1500-tc-fit-score-floor.safetensors --data data/mixed3000 --out runs/completion-mixed3000 --device cpu
# The test-time settings of completion-mixed3000.yaml's inference section:
rfdnet export-weights runs/completion-mixed3000/last.pt --out runs/rfdnet-synth.safetensors --mesh-threshold 0.65 --class-mesh-thresholds 0.85,0.7,0.5,0.65,0.7,0.6,0.5,0.65 --mesh-fit-iterations 15 --mesh-score-distance 0.04 --floor-snap-distance 0.1

# --- Scores on the held-out test split (mixed150's 15 test rooms), and their page ------------------
python tools/eval_model.py --weights runs/rfdnet-synth.safetensors --data data/mixed150 --split test --precision fp32 --out-prefix docs/results/eval/rfdnet-synth-mixed150-test
python tools/shape_report.py --with-joint docs/results/eval/rfdnet-synth-mixed150-test --picture docs/images/shape_scenes.png \
    --made-with "python tools/eval_model.py --weights rfdnet/weights/rfdnet-synth.safetensors --data data/mixed150 --split test --precision fp32 --out-prefix docs/results/eval/rfdnet-synth-mixed150-test"
# To ship: cp runs/rfdnet-synth.safetensors rfdnet/weights/rfdnet-synth.safetensors
