#!/usr/bin/env bash
# Make the working tree that a device call copies small, for the calls that carry the site bundle.
#
# A call copies the tracked and untracked-but-not-ignored files plus its carry, 64 MiB in all. The
# tracked tree is ~40 MB, ~32 MB of it three binaries no bundle call needs (the shipped
# controller, its discriminator and the in-betweener's weights), so only one 22-MiB bundle part
# fits beside it: four calls to bring the bundle over. With them hidden (untracked here and
# git-excluded) the tree is ~8.5 MB and two parts travel per call: two calls.
#
#   bash experiments/lean_tree.sh hide   # before the bundle calls (carry .d1+.d2, then .d3+.d4)
#   bash experiments/lean_tree.sh show   # after them: the files are tracked again, nothing lost
#
# The files never leave the disk; only git's index and .git/info/exclude change. While hidden, a
# pre-commit hook refuses every commit (a commit would delete them from the repository).
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
list=.git/lean_tree.list
hook=.git/hooks/pre-commit
begin="# lean_tree: begin" end="# lean_tree: end"
case "${1:-}" in
  hide)
    [ -f "$list" ] && { echo "lean_tree: already hidden ($(wc -l < "$list") files)"; exit 0; }
    git ls-files mjxrestore/data/policies/default.msgpack \
      experiments/results/pretrain_state/disc.msgpack \
      'mjxrestore/data/models/inbetween/params/ocdbt.process_0/d/*' > "$list"
    [ -s "$list" ] || { rm -f "$list"; echo "lean_tree: nothing to hide"; exit 1; }
    git rm -q --cached --pathspec-from-file="$list"
    { echo "$begin"; sed 's|^|/|' "$list"; echo "$end"; } >> .git/info/exclude
    if [ ! -e "$hook" ]; then
      mkdir -p .git/hooks
      printf '#!/bin/sh\necho "lean_tree: big files hidden; run: bash experiments/lean_tree.sh show" >&2\nexit 1\n' > "$hook"
      chmod +x "$hook"
      echo lean_tree > "$list.hook"
    fi
    echo "lean_tree: hid $(wc -l < "$list") files; tracked tree now" \
      "$(git ls-files -z | xargs -0 du -cb 2>/dev/null | tail -1 | cut -f1) bytes"
    ;;
  show)
    [ -f "$list" ] || { echo "lean_tree: nothing hidden"; exit 0; }
    git reset -q --pathspec-from-file="$list"
    sed -i "/^$begin\$/,/^$end\$/d" .git/info/exclude
    if [ -f "$list.hook" ]; then rm -f "$hook" "$list.hook"; fi
    rm -f "$list"
    git status --short
    echo "lean_tree: shown again"
    ;;
  *) echo "usage: bash experiments/lean_tree.sh hide|show" >&2; exit 2 ;;
esac
