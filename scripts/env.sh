# Sourced by the scripts: one shared target directory outside the clone, so a fresh clone
# (and CI) reuses earlier builds of tract and iceoryx2 instead of spending 15 minutes on them.
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/refsense-target}"
export CARGO_TERM_COLOR="${CARGO_TERM_COLOR:-never}"
