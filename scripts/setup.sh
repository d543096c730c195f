#!/usr/bin/env bash
# Installs what a fresh Debian/Ubuntu machine lacks to build refsense: the ALSA headers the
# `alsa` crate links against, pkg-config, and for capture's `v4l2` feature (which CI builds,
# lints and tests) libclang with its builtin headers (bindgen in `v4l2-sys-mit`) and the
# kernel's UAPI headers (linux/videodev2.h). Idempotent; quiet when all is there.
# Also the Python venv of the independent MCAP check (scripts/mcap_check.py, run by
# tests/tests/foxglove_record.rs): $REFSENSE_PY_VENV, default $HOME/.cache/refsense-py, with the
# pinned scripts/requirements-check.txt; reinstalled only when that file changes.
set -euo pipefail
need=()
# The host architecture's package: with another architecture's copy installed too (the arm64
# build's multiarch ALSA), a bare `dpkg -s libasound2-dev` is ambiguous and fails.
ARCH="$(dpkg --print-architecture)"
dpkg -s "libasound2-dev:$ARCH" >/dev/null 2>&1 || need+=(libasound2-dev)
dpkg -s libclang-dev >/dev/null 2>&1 || need+=(libclang-dev)
dpkg -s "linux-libc-dev:$ARCH" >/dev/null 2>&1 || need+=(linux-libc-dev)
command -v pkg-config >/dev/null 2>&1 || need+=(pkg-config)
# The C++ compiler refsense-client's test builds examples/cpp/follow.cpp with.
command -v c++ >/dev/null 2>&1 || need+=(g++)
command -v python3 >/dev/null 2>&1 || need+=(python3)
# `python3 -m venv` needs ensurepip, a package of its own on Debian/Ubuntu.
python3 -c 'import ensurepip' >/dev/null 2>&1 || need+=(python3-venv)
if [ ${#need[@]} -gt 0 ]; then
  echo "setup: installing ${need[*]}" >&2
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}" >/dev/null
fi
command -v cargo >/dev/null || { echo "setup: cargo not found: install Rust (rustup) first" >&2; exit 1; }

VENV="${REFSENSE_PY_VENV:-$HOME/.cache/refsense-py}"
REQ="$(cd "$(dirname "$0")" && pwd)/requirements-check.txt"
STAMP="$VENV/.refsense-requirements.sha256"
want="$(sha256sum "$REQ" | cut -d' ' -f1)"
if [ ! -x "$VENV/bin/python" ] || [ "$(cat "$STAMP" 2>/dev/null)" != "$want" ]; then
  echo "setup: installing the MCAP check's Python packages into $VENV" >&2
  python3 -m venv "$VENV"
  "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check -r "$REQ"
  echo "$want" > "$STAMP"
fi
