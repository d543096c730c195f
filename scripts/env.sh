# Sourced by the scripts. Cargo's build dir (dependencies, fingerprints, incremental state) is
# shared outside the clone, so a fresh clone (and CI) reuses earlier builds of tract and
# iceoryx2 instead of spending 15-20 minutes on them. The final artefacts (the service
# binaries the multi-process tests start) stay in the checkout's own `target/`, so another
# clone's build is never what this checkout tests.
export CARGO_BUILD_BUILD_DIR="${CARGO_BUILD_BUILD_DIR:-$HOME/.cache/refsense-target}"
export CARGO_TERM_COLOR="${CARGO_TERM_COLOR:-never}"
