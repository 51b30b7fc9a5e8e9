#!/usr/bin/env bash
# Build the site bundle that experiments/device_setup.sh unpacks on the GPU machine.
# Needs the wheels from ../shared/tools/device-wheels.sh (in .whl/) and the warp-lang parts from
# ../shared/tools/device-warp.sh (in .w1 ... .wN/). Unpacks them (cp312 x86-64 wheels unpack as
# plain folders), drops what the GPU run never loads (warp's CPU compiler, examples, tests, MuJoCo's
# studio, MJX's test data), compresses with xz (the deflate wheels come to 176 MiB, this to ~86 MiB)
# and splits into PARTS parts (default 4) small enough to travel beside the working tree (64 MiB a
# call, the tree included: with the shipped in-betweener and controller the tree is ~35 MiB, so a
# third of the ~86 MiB bundle only just fits beside it and a quarter (~22 MiB) is the most that
# does with room to spare; carry a pre-training state, .pt/ of ~16 MiB, in a call of its own).
# Part i of N is .d<i+1>/dpart<i>of<N>.
set -euo pipefail
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
cat .w*/part* > "$tmp/warp.whl"
mkdir "$tmp/site"
for w in .whl/*.whl "$tmp/warp.whl"; do unzip -q -o "$w" -d "$tmp/site"; done
rm -rf "$tmp/site/warp/bin/warp-clang.so" "$tmp/site/warp/examples" "$tmp/site/warp/tests" \
  "$tmp/site/mujoco/experimental" "$tmp/site/mujoco/mjx/test_data" "$tmp/site/mujoco/mjx/integration_test"
find "$tmp/site" -name "*_test.py" -delete
tar cf - -C "$tmp/site" . | xz -T0 -6 > "$tmp/site.tar.xz"
parts=${PARTS:-4}
split -n "$parts" -d -a 1 "$tmp/site.tar.xz" "$tmp/dpart"
rm -rf .d[0-9]
for i in $(seq 1 "$parts"); do
  d=".d$i"; grep -qx "/$d/" .git/info/exclude 2>/dev/null || echo "/$d/" >> .git/info/exclude
  mkdir "$d"; mv "$tmp/dpart$((i - 1))" "$d/dpart$((i - 1))of$parts"
done
du -sh .d[0-9]
