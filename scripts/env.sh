# Sourced by the scripts. Cargo's build dir (dependencies, fingerprints, incremental state) is
# shared outside the clone, so a fresh clone (and CI) reuses earlier builds of tract and
# iceoryx2 instead of spending 15-20 minutes on them. The final artefacts (the service
# binaries the multi-process tests start) stay in the checkout's own `target/`, so another
# clone's build is never what this checkout tests.
export CARGO_BUILD_BUILD_DIR="${CARGO_BUILD_BUILD_DIR:-$HOME/.cache/refsense-target}"
export CARGO_TERM_COLOR="${CARGO_TERM_COLOR:-never}"
# The one feature set of every script's build, lint and test (demo.sh, test.sh, soak.sh,
# .ci/run): the same features, so each command reuses the others' artefacts, and the V4L2
# camera path (capture's `v4l2` feature: bindgen, libclang from scripts/setup.sh) is compiled,
# linted and unit-tested in CI. Its v4l2loopback test says SKIPPED where there is no device.
export REFSENSE_FEATURES="${REFSENSE_FEATURES:-capture/v4l2}"
