#!/usr/bin/env bash
# Ship what a lent-GPU call returned (files fetched from $OUT into DIR): the pre-trained policy as
# the package's default controller (mjxrestore/data/policies/default.msgpack + .json header, with
# its eval table and training curve beside it) and the in-betweener model folder
# (mjxrestore/data/models/inbetween). Only what DIR holds is installed. A DIR with a training state
# (state.json + state-a.NN, what job_pretrain returns) and no policy.msgpack ships the policy and
# discriminator exported from the state (pretrain_gpu.py --export-only), the discriminator as
# experiments/results/pretrain_state/disc.msgpack (the fallback a session without .pt/ resumes
# from); carry the state itself as .pt/ to resume with the optimisers.
# Usage: experiments/install_gpu_results.sh DIR
set -euo pipefail
src=${1:?usage: $0 DIR}
pol=mjxrestore/data/policies
if [ -f "$src/state.json" ] && [ ! -f "$src/policy.msgpack" ]; then
  exp=$(mktemp -d)
  python experiments/pretrain_gpu.py --export-only --resume "$src" --out "$exp"
  for f in eval.json metrics.jsonl; do [ -f "$src/$f" ] && cp "$src/$f" "$exp/"; done
  mkdir -p experiments/results/pretrain_state && cp "$exp/disc.msgpack" experiments/results/pretrain_state/
  src=$exp
fi
if [ -f "$src/policy.msgpack" ] && [ -f "$src/policy.msgpack.json" ]; then
  mkdir -p "$pol"
  cp "$src/policy.msgpack" "$pol/default.msgpack"
  cp "$src/policy.msgpack.json" "$pol/default.msgpack.json"
  for f in eval.json metrics.jsonl; do [ -f "$src/$f" ] && cp "$src/$f" "$pol/default_${f}"; done
  echo "installed the default controller: $(ls -la "$pol" | tail -n +2 | awk '{print $5, $9}' | tr '\n' ' ')"
fi
if [ -f "$src/ib_model.tgz" ]; then
  dst=mjxrestore/data/models/inbetween
  tmp=$(mktemp -d); tar xzf "$src/ib_model.tgz" -C "$tmp"
  rm -rf "$dst"; mkdir -p "$(dirname "$dst")"; mv "$tmp/model" "$dst"; rm -rf "$tmp"
  echo "installed the in-betweener: $(du -sh "$dst" | cut -f1) in $dst"
fi
