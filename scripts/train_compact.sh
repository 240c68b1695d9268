#!/usr/bin/env bash
# The shipped checkpoint's whole chain (checkpoints/compact_default/README.md): its dataset, the
# autoencoders, the diffusion UNet. Idempotent: each step resumes where it stopped.
#   bash scripts/train_compact.sh            # DATA=data/compact, runs under out/
# Timings go to out/dataset.time and out/<run folder name>.time (GNU time -v).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
DATA=${DATA:-data/compact}
AE=${AE:-out/compact_ae_v3}
LDM=${LDM:-out/compact_ldm_v3}
THREADS=${THREADS:-2}
AE_STEPS=${AE_STEPS:-1500}
DIFFUSION_STEPS=${DIFFUSION_STEPS:-}   # empty: the preset's 2,000 (make train-compact-long: 6,000)
STEPS_FLAG=()
[ -n "$DIFFUSION_STEPS" ] && STEPS_FLAG=(--steps "$DIFFUSION_STEPS")
TIME=(/usr/bin/time -v)
command -v /usr/bin/time >/dev/null 2>&1 || TIME=()
mkdir -p out

# 800 subjects x 4 maps rendered at the model's 64 px (the compact preset trains on 64 x 64).
"${TIME[@]}" -o out/dataset.time "$PY" -m datagen.render_uv --envmaps envmaps/ --out "$DATA" \
    --num-subjects 800 --res 64 --workers 2
"${TIME[@]}" -o "out/$(basename "$AE").time" "$PY" -m relightify.train autoencoders --data "$DATA" \
    --out "$AE" --threads "$THREADS" --steps "$AE_STEPS" --mirror-augment 0.5 \
    --keep-best-autoencoders
"${TIME[@]}" -o "out/$(basename "$LDM").time" "$PY" -m relightify.train diffusion --data "$DATA" \
    --autoencoders "$AE" --out "$LDM" --threads "$THREADS" --mirror-augment 0.5 "${STEPS_FLAG[@]}"
echo "train_compact: done; the candidate checkpoint is $LDM/model_best.safetensors"
