#!/usr/bin/env bash
# LeRobot's own trainer on a fresh legnav export: ACT and Diffusion, 5 steps each, on CPU (and
# VQ-BeT, which takes one image, on an export of one camera, --cameras chest).
#
#   bench/lerobot_train.sh [WORK]
#
# legnav: the one on PATH (the project's virtualenv). lerobot runs from a virtualenv of its own,
# LEROBOT_VENV (default ~/lerobot-venv), made here when it has no lerobot-train: lerobot 0.4.4 pins
# torch below 2.11, so it cannot share the suite's; its install is several GB (a CUDA torch). It
# needs Debian's ffmpeg for torchcodec's video decoding. Offline: ACT's backbone starts from random
# weights (its default, ImageNet weights, is a download), the hub is never asked.
set -euo pipefail
W=${1:-/tmp/lerobot_train}
VENV=${LEROBOT_VENV:-$HOME/lerobot-venv}
if [ ! -x "$VENV/bin/lerobot-train" ]; then
  python3 -m venv "$VENV"
  nice -n 10 "$VENV/bin/pip" install -q torch==2.9.1
  nice -n 10 "$VENV/bin/pip" install -q lerobot==0.4.4
fi
rm -rf "$W"
mkdir -p "$W"
export LEGNAV_CACHE_DIR=$W/cache HF_HOME=$W/hf HF_HUB_OFFLINE=1 HF_DATASETS_OFFLINE=1 WANDB_MODE=disabled
echo "lerobot $("$VENV/bin/python" -c 'import importlib.metadata as m; print(m.version("lerobot"), "torch", m.version("torch"))')"
set -x
legnav sim demos -n 20 --steps 10 --image-size 64 --seed 0 --quiet -o "$W/demos"
legnav convert "$W/demos" -o "$W/ds" --to lerobot --no-progress
legnav convert "$W/demos" -o "$W/ds_chest" --to lerobot --cameras chest --no-progress
set +x
# what LeRobot's own loader hands a policy: the action a float vector, the move beside it
HF_HUB_OFFLINE=1 "$VENV/bin/python" - "$W/ds" <<'PY'
import sys
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.datasets.utils import dataset_to_policy_features

ds = LeRobotDataset("local/legnav", root=sys.argv[1])
item = ds[5]
print("action", item["action"].dtype, list(item["action"].shape), item["action"].tolist(),
      "action.discrete", int(item["action.discrete"]), "| stats mean", ds.meta.stats["action"]["mean"].tolist())
print("policy features:", {k: (v.type.name, v.shape) for k, v in dataset_to_policy_features(ds.meta.features).items()})
PY
set -x
for policy in act diffusion vqbet; do
  extra=() root=$W/ds
  [ "$policy" = act ] && extra=(--policy.pretrained_backbone_weights=null)
  # VQ-BeT: one image, cropped within the 64 px frames (its default crop is 84 px)
  [ "$policy" = vqbet ] && extra=('--policy.crop_shape=[56,56]') root=$W/ds_chest
  nice -n 10 "$VENV/bin/lerobot-train" --dataset.root="$root" --dataset.repo_id=local/legnav \
    --policy.type=$policy --steps=5 --batch_size=2 --policy.device=cpu --wandb.enable=false \
    --policy.push_to_hub=false --log_freq=1 --save_checkpoint=false --num_workers=0 \
    --output_dir="$W/train_$policy" "${extra[@]}" 2>&1 | tee "$W/train_$policy.log"
done
set +x
echo "loss lines:"
grep -h "loss:" "$W"/train_*.log
