# Source at the start of every lent-GPU call:  source experiments/device_setup.sh
#
# The GPU machine has JAX/Flax/Optax/Orbax but not MuJoCo, MJX or Warp, and no package registry.
# We carry them as one xz tarball of an already unpacked site folder (mujoco, mujoco_mjx with its
# bundled mujoco_warp, warp-lang without its CPU compiler, trimesh, jaxlie, omegaconf), split into
# parts that travel in consecutive calls (.d1, .d2, .d3: git-excluded folders made by
# experiments/make_device_bundle.sh). Parts are collected under /root/devbundle, which survives
# while the machine stays warm; once all are there the site is unpacked to /root/site.
_bundle=/root/devbundle
mkdir -p "$_bundle"
for _d in .d[0-9]; do
  [ -d "$_d" ] && cp "$_d"/dpart* "$_bundle"/ 2>/dev/null
done
if [ ! -f /root/site/.complete ]; then
  # Parts are named dpart<i>of<N>; unpack once all N are here.
  _n=$(ls "$_bundle" | sed -n 's/^dpart[0-9]*of\([0-9]*\)$/\1/p' | head -1)
  if [ -n "$_n" ] && [ "$(ls "$_bundle" | grep -c "of$_n\$")" -eq "$_n" ]; then
    rm -rf /root/site && mkdir -p /root/site
    for _i in $(seq 0 $((_n - 1))); do cat "$_bundle/dpart${_i}of$_n"; done \
      | python3 -c "import sys, tarfile; tarfile.open(fileobj=sys.stdin.buffer, mode='r|xz').extractall('/root/site')" \
      && touch /root/site/.complete && echo "device_setup: site unpacked ($(du -sh /root/site | cut -f1))"
  else
    echo "device_setup: bundle incomplete: $(ls "$_bundle" | tr '\n' ' ')"
  fi
fi
export PYTHONPATH=/root/site:$PWD PYTHONUNBUFFERED=1
export JAX_COMPILATION_CACHE_DIR=/root/jax_cache
