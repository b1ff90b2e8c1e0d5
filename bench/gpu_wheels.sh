#!/usr/bin/env bash
# Downloads, into .whl/, the pure-Python dependencies of jaxhighway and algos/ that the
# GPU machines' image lacks (it has jax with CUDA, flax, optax, chex, tensorstore, numpy,
# matplotlib, imageio and pillow; Python 3.12). bench/gpu_run.sh installs them there.
# Run from the repository root, on a machine with the package registry.
set -euo pipefail
mkdir -p .whl
platforms=(--platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64
           --platform manylinux2014_x86_64)
for pkg in gymnasium==1.3.0 farama-notifications==0.0.6 tyro==1.0.17 docstring-parser==0.18.0 \
           typeguard==4.7.0 distrax==0.1.9 tfp-nightly==0.26.0.dev20261128 dm-tree==0.1.10 \
           gast==0.7.0 decorator==5.3.2 flashbax==0.1.3; do
  python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 \
    --implementation cp "${platforms[@]}" -d .whl "$pkg"
done
du -sh .whl
