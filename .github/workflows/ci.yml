# The project's CI where users run CI: the same scripts as .ci/run, one step each (no second copy of
# the steps). Phase 1 is README exactly; phase 2 installs the extras README documents and runs what
# needs them and the slow tests (a skip there is a failure); then the reproducibility job, which
# compares every episode row with reference/repro/<cpu family>/ (docs/reliability.md).
name: ci
on:
  push:
  pull_request:
  workflow_dispatch:
jobs:
  readme-extras-repro:
    runs-on: ubuntu-24.04
    timeout-minutes: 120
    env:
      MUJOCO_GL: egl
      # PyPI's Linux torch wheels are CUDA builds of several GB; the CPU wheel of the pinned
      # torch==2.13.0 (constraints-cpu.txt) comes from PyTorch's CPU index
      PIP_EXTRA_INDEX_URL: https://download.pytorch.org/whl/cpu
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: EGL and OSMesa for headless MuJoCo rendering
        run: sudo apt-get update -qq && sudo apt-get install -y -qq libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri libosmesa6
      - name: "phase 1: README's install and test command"
        run: .ci/readme
      - name: "phase 2: the extras README documents, the tests that need them, the slow tests"
        run: .ci/extras
      - name: the reproducibility job
        run: .ci/repro --quiet
      - name: keep CI's logs and the reproducibility diff
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: ci-results
          path: results/ci/
          if-no-files-found: ignore
