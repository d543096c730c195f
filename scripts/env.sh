# Sourced by the scripts. Cargo's build dir (dependencies, fingerprints, incremental state) is
# shared outside the clone, so a fresh clone (and CI) reuses earlier builds of tract and
# iceoryx2 instead of spending 15-20 minutes on them. The final artefacts (the service
# binaries the multi-process tests start) stay in the checkout's own `target/`, so another
# clone's build is never what this checkout tests.
# Caveat: the workspace's own crates of two checkouts share their artefacts here too, and cargo
# judges them fresh by file times, so a checkout whose sources are older than the other's last
# build can get that build (seen 2026-12-21: a worktree of an older commit built a bench, then
# the main checkout's `cargo bench` reused it). A fresh clone (CI) is always newer; for builds
# of two commits side by side, give one its own CARGO_BUILD_BUILD_DIR.
export CARGO_BUILD_BUILD_DIR="${CARGO_BUILD_BUILD_DIR:-$HOME/.cache/refsense-target}"
export CARGO_TERM_COLOR="${CARGO_TERM_COLOR:-never}"
# The one feature set of every script's build, lint and test (demo.sh, test.sh, soak.sh,
# .ci/run): the same features, so each command reuses the others' artefacts, and the V4L2
# camera path (capture's `v4l2` feature: bindgen, libclang from scripts/setup.sh) is compiled,
# linted and unit-tested in CI. Its v4l2loopback test says SKIPPED where there is no device.
export REFSENSE_FEATURES="${REFSENSE_FEATURES:-capture/v4l2}"
# The shared build dir grows with every checkout: each clone's path gives its own copy of the
# workspace's crates and of their incremental state. A disk that fills up mid-build kills the
# linker (CI once failed with "ld terminated with signal 7 [Bus error]" at 68 MB free). So
# before any build: when the disk holding the build dir has less than REFSENSE_MIN_FREE_GB
# (default 20) free, drop the incremental state; if that is not enough, the whole build dir
# (the next build is then cold, about 20 minutes). Each step is said on stderr.
refsense_free_gb() {
  local dir="$1"
  while [ ! -d "$dir" ]; do dir="$(dirname "$dir")"; done
  df -Pk "$dir" | awk 'NR == 2 { print int($4 / 1048576) }'
}
refsense_guard_disk() {
  local min="${REFSENSE_MIN_FREE_GB:-20}" dir="$CARGO_BUILD_BUILD_DIR" free
  free="$(refsense_free_gb "$dir")"
  [ "$free" -ge "$min" ] && return 0
  echo "env.sh: ${free} GB free beside $dir (want ${min} GB): removing its incremental state" >&2
  rm -rf "$dir"/*/incremental
  free="$(refsense_free_gb "$dir")"
  [ "$free" -ge "$min" ] && return 0
  echo "env.sh: still ${free} GB free: removing the build dir $dir (the next build is cold)" >&2
  rm -rf "$dir"
  free="$(refsense_free_gb "$dir")"
  if [ "$free" -lt "$min" ]; then
    echo "env.sh: only ${free} GB free on the disk of $dir after removing it; the build may fail for lack of space" >&2
  fi
}
refsense_guard_disk
