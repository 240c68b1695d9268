#!/usr/bin/env bash
# The 60-minute chain of checkpoints/compact_60min (its README.md): its dataset, the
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
# Checkpoints (validation, latent statistics, the model files, a restart point): the autoencoder
# stage's checkpoint encodes the whole training split for its latent statistics (about 40 s
# here), so the chain checkpoints at half-way and the end of that stage (--keep-best-autoencoders
# chooses between the two), and every 1,000 steps of the 2,000-step diffusion stage (every 500
# of a longer one, make train-compact-long, as compact_long was made). None of this changes the
# weights (each step's draws are seeded by (seed, step)).
DIFFUSION_STEPS=${DIFFUSION_STEPS:-}   # empty: the preset's 2,000 (make train-compact-long: 6,000)
AE_CHECKPOINT_EVERY=${AE_CHECKPOINT_EVERY:-750}
if [ -n "$DIFFUSION_STEPS" ]; then LDM_CHECKPOINT_EVERY=${LDM_CHECKPOINT_EVERY:-500}
else LDM_CHECKPOINT_EVERY=${LDM_CHECKPOINT_EVERY:-1000}; fi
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
    --keep-best-autoencoders --checkpoint-every "$AE_CHECKPOINT_EVERY"
"${TIME[@]}" -o "out/$(basename "$LDM").time" "$PY" -m relightify.train diffusion --data "$DATA" \
    --autoencoders "$AE" --out "$LDM" --threads "$THREADS" --mirror-augment 0.5 \
    --checkpoint-every "$LDM_CHECKPOINT_EVERY" "${STEPS_FLAG[@]}"
echo "train_compact: done; the candidate checkpoint is $LDM/model_best.safetensors"
