#!/usr/bin/env bash
# Installs refsense on a NAO over SSH: the NAO build's binaries, the models the services load,
# the pipeline and team configs, this robot's layer, and the systemd user unit; then (re)starts it.
#
#   deploy/install.sh [options] ROBOT|ADDRESS
#     ROBOT      a name in deploy/robots/ (ROBOT.toml gives [deploy] address/user and [robot])
#     ADDRESS    a host name or IP; the robot layer then comes from --robot (else the defaults)
#   --robot NAME|FILE   robot layer to install (default: ROBOT's own file)
#   --user USER         SSH user (default: the robot file's [deploy] user, else nao)
#   --prefix DIR        install directory on the robot (default: /home/USER/refsense)
#   --no-start          copy and enable, but do not (re)start the service
#   --tar               copy with tar over ssh instead of rsync (a robot without rsync)
#   --strip             strip the binaries' line tables (smaller copy, backtraces without lines)
#   --dry-run           print exactly what would be copied and run; touch nothing remote
# Environment: NAO_TARGET_DIR (the NAO build, as scripts/nao-build.sh), SSH_OPTS.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"

usage() { sed -n '2,15p' "$0" | sed 's/^# \{0,1\}//' >&2; exit 2; }
DRY=0 START=1 TAR=0 STRIP=0 ROBOT_ARG="" USER_ARG="" PREFIX="" TARGET=""
while [ $# -gt 0 ]; do
  case "$1" in
    --dry-run) DRY=1 ;;
    --no-start) START=0 ;;
    --tar) TAR=1 ;;
    --strip) STRIP=1 ;;
    --robot) ROBOT_ARG="${2:?--robot needs a value}"; shift ;;
    --user) USER_ARG="${2:?--user needs a value}"; shift ;;
    --prefix) PREFIX="${2:?--prefix needs a value}"; shift ;;
    -h|--help) usage ;;
    -*) echo "install: unknown option $1" >&2; usage ;;
    *) [ -z "$TARGET" ] || { echo "install: one robot at a time ($TARGET, $1)" >&2; exit 2; }
       TARGET="$1" ;;
  esac
  shift
done
[ -n "$TARGET" ] || usage

# A value of a `key = "value"` line in one [table] of a robot file (flat TOML only).
toml_get() { # file table key
  awk -v t="[$2]" -v k="$3" '
    /^[[:space:]]*\[/ { gsub(/[[:space:]]/, ""); in_t = ($0 == t); next }
    in_t && $0 ~ "^[[:space:]]*" k "[[:space:]]*=" {
      sub(/^[^=]*=[[:space:]]*/, ""); sub(/[[:space:]]*(#.*)?$/, ""); gsub(/^"|"$/, ""); print; exit
    }' "$1"
}
robot_file() { # NAME|FILE -> path
  if [ -f "$1" ]; then echo "$1"
  elif [ -f "$ROOT/deploy/robots/$1.toml" ]; then echo "$ROOT/deploy/robots/$1.toml"
  else echo "install: no robot file $1 or deploy/robots/$1.toml" >&2; exit 1
  fi
}

ROBOT_FILE=""
if [ -f "$ROOT/deploy/robots/$TARGET.toml" ]; then
  ROBOT_FILE="$ROOT/deploy/robots/$TARGET.toml"
  ADDRESS="$(toml_get "$ROBOT_FILE" deploy address)"
  [ -n "$ADDRESS" ] || { echo "install: $ROBOT_FILE has no [deploy] address" >&2; exit 1; }
else
  ADDRESS="$TARGET"
fi
[ -z "$ROBOT_ARG" ] || ROBOT_FILE="$(robot_file "$ROBOT_ARG")"
SSH_USER="${USER_ARG:-}"
[ -n "$SSH_USER" ] || { [ -n "$ROBOT_FILE" ] && SSH_USER="$(toml_get "$ROBOT_FILE" deploy user)"; } || true
SSH_USER="${SSH_USER:-nao}"
PREFIX="${PREFIX:-/home/$SSH_USER/refsense}"
HOST="$SSH_USER@$ADDRESS"
[[ "$PREFIX" =~ ^/[A-Za-z0-9_./-]+$ ]] || { echo "install: --prefix $PREFIX: expected an absolute path of letters, digits, _ . / -" >&2; exit 2; }
SSH=(ssh ${SSH_OPTS:-} -o BatchMode=yes -o ConnectTimeout=10)

BUILD="${NAO_TARGET_DIR:-$HOME/.cache/refsense-nao-target}/x86_64-unknown-linux-gnu/release"
BINS=(supervisor capture audio-feature whistle-inference pose-inference team-comms)
# What the services load (deploy/pipeline.toml): each model with the MANIFEST.toml beside it
# (whistle-inference reads its threshold and debounce from there) and its licence files.
MODELS=(
  models/whistle/whistle-ckcnn-tiny.onnx models/whistle/MANIFEST.toml
  models/movenet/movenet-singlepose-lightning-v4.onnx models/movenet/MANIFEST.toml
  models/movenet/LICENSE.movenet-Apache-2.0.txt models/movenet/NOTICE
  models/gesture/gesture-mlp.onnx models/gesture/MANIFEST.toml
  models/gesture/LICENSE.pose-classification-kit-MIT.txt
)

# --- stage the tree exactly as it will be on the robot ------------------------------------------
STAGE="${NAO_STAGE_DIR:-$HOME/.cache/refsense-nao/stage}/$ADDRESS"
rm -rf "$STAGE"
mkdir -p "$STAGE/bin" "$STAGE/deploy" "$STAGE/docs"
missing=()
for b in "${BINS[@]}"; do
  if [ -x "$BUILD/$b" ]; then cp "$BUILD/$b" "$STAGE/bin/"; else missing+=("$b"); continue; fi
  [ "$STRIP" = 0 ] || strip --strip-debug "$STAGE/bin/$b"
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "install: not built for the NAO: ${missing[*]} (in $BUILD): run scripts/nao-build.sh" >&2
  [ "$DRY" = 1 ] || exit 1
fi
# The client library the team's robot software links (shared/client), with its header.
LIB="$BUILD/librefsense_client.so"
if [ -f "$LIB" ]; then
  mkdir -p "$STAGE/lib" "$STAGE/include"
  cp "$LIB" "$STAGE/lib/"
  [ "$STRIP" = 0 ] || strip --strip-debug "$STAGE/lib/librefsense_client.so"
  cp "$ROOT/shared/client/include/refsense_client.h" "$STAGE/include/"
else
  echo "install: $LIB not built: no client library for the robot (scripts/nao-build.sh builds it)" >&2
fi
for m in "${MODELS[@]}"; do
  mkdir -p "$STAGE/$(dirname "$m")"
  cp "$ROOT/$m" "$STAGE/$m"
done
cp "$ROOT/deploy/pipeline.toml" "$ROOT/deploy/team-comms.toml" "$STAGE/deploy/"
if [ -n "$ROBOT_FILE" ]; then
  cp "$ROBOT_FILE" "$STAGE/deploy/robot.toml"
else
  echo "install: no robot file for $TARGET: the [robot] defaults of deploy/pipeline.toml apply" >&2
  printf '# No robot file was given to deploy/install.sh: the defaults of pipeline.toml apply.\n[robot]\n' \
    >"$STAGE/deploy/robot.toml"
fi
cp "$ROOT/docs/nao.md" "$STAGE/docs/" 2>/dev/null || true
sed "s|@PREFIX@|$PREFIX|g" "$ROOT/deploy/refsense.service" >"$STAGE/deploy/refsense.service"

# The layered config must load here already: a typo should fail before anything is copied.
# (The NAO build runs on this x86-64 machine too.)
CHECK="$STAGE/bin/supervisor"
[ -x "$CHECK" ] || CHECK="$ROOT/target/debug/supervisor"
if [ -x "$CHECK" ]; then
  "$CHECK" check --config "$STAGE/deploy/pipeline.toml" --robot "$STAGE/deploy/robot.toml" \
    >"$STAGE.services.json"
  # The robot's paths, not the staging directory's.
  sed -i "s|$STAGE|$PREFIX|g" "$STAGE.services.json"
else
  echo "install: no supervisor binary to check the configuration with" >&2
  : >"$STAGE.services.json"
fi

# --- the commands -------------------------------------------------------------------------------
UNIT_DIR='~/.config/systemd/user'
REMOTE_SETUP="mkdir -p $PREFIX $UNIT_DIR"
if [ "$TAR" = 1 ]; then
  COPY=(sh -c "tar -C $STAGE -czf - . | ${SSH[*]} $HOST \"rm -rf $PREFIX/bin $PREFIX/lib $PREFIX/include $PREFIX/models $PREFIX/deploy && tar -C $PREFIX -xzf -\"")
else
  COPY=(rsync -az --delete --info=stats1 -e "${SSH[*]}" "$STAGE/" "$HOST:$PREFIX/")
fi
ACTIVATE="cp $PREFIX/deploy/refsense.service $UNIT_DIR/refsense.service && systemctl --user daemon-reload && systemctl --user enable refsense.service"
[ "$START" = 0 ] || ACTIVATE="$ACTIVATE && systemctl --user restart refsense.service && sleep 3 && $PREFIX/bin/supervisor status --config $PREFIX/deploy/pipeline.toml"

# A command line as a shell would read it back: words with spaces or specials in '...'.
show() {
  local out="" w
  for w in "$@"; do
    if [[ "$w" =~ ^[A-Za-z0-9_./:@=,+-]+$ ]]; then out+=" $w"; else out+=" '$w'"; fi
  done
  echo " ${out# }"
}

echo "install: $TARGET -> $HOST:$PREFIX (robot layer: ${ROBOT_FILE:-none, defaults})"
if [ "$DRY" = 1 ]; then
  echo "dry run: would copy these files (staged in $STAGE):"
  (cd "$STAGE" && find . -type f -printf '%P\t%s\n' | sort |
    awk -F'\t' '{ printf "  %-58s %12s bytes\n", $1, $2; n++; s += $2 }
      END { printf "  %d files, %.1f MiB\n", n, s / 1048576 }')
  echo "robot layer (deploy/robot.toml):"
  sed 's/^/  | /' "$STAGE/deploy/robot.toml"
  echo "services the supervisor will start (supervisor check):"
  sed 's/^/  /' "$STAGE.services.json"
  echo "would run:"
  show "${SSH[@]}" "$HOST" "$REMOTE_SETUP"
  show "${COPY[@]}"
  show "${SSH[@]}" "$HOST" "$ACTIVATE"
  exit 0
fi

"${SSH[@]}" "$HOST" "$REMOTE_SETUP"
"${COPY[@]}"
"${SSH[@]}" "$HOST" "$ACTIVATE"
echo "install: done. Logs: ssh $HOST journalctl --user -u refsense -f"
