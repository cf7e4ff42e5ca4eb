#!/usr/bin/env bash
# Idempotent set-up: Debian packages (when root), then .venv with every dependency pinned.
# Safe to run many times; a stamp keyed on the lock file makes a no-change run take ~1 s.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
PY=${PYTHON:-python3}
LOCK=requirements.lock

say() { printf '[setup] %s\n' "$*"; }

debian_packages() {
  local need=(libusb-1.0-0 libvulkan1 build-essential libgl1 libglib2.0-0 iproute2)
  local missing=()
  for p in "${need[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
  # Mesa 25 lavapipe (software Vulkan) lives in bookworm-backports; stock Mesa 22 lacks a
  # feature SAPIEN's renderer needs. Check the installed version, not just the name.
  local mesa_ok=0
  if dpkg -s mesa-vulkan-drivers >/dev/null 2>&1; then
    case "$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers)" in 2[5-9].*|[3-9][0-9].*) mesa_ok=1 ;; esac
  fi
  if [ ${#missing[@]} -eq 0 ] && [ $mesa_ok = 1 ]; then say "Debian packages present"; return; fi
  if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null; then
    say "not root (or no apt): please install ${missing[*]} and mesa-vulkan-drivers>=25 (bookworm-backports)"
    say "continuing; rendering tests will skip without a Vulkan device"
    return
  fi
  local src=/etc/apt/sources.list.d/debian.sources
  local bp=/etc/apt/sources.list.d/hanging-backports.sources
  if [ ! -f "$bp" ] && [ -f "$src" ]; then
    # Reuse the machine's own mirror and keyring: copy URIs and Signed-By of the main source.
    local uris signed
    uris=$(awk '/^URIs:/{print $2; exit}' "$src")
    signed=$(awk '/^Signed-By:/{print $2; exit}' "$src")
    say "adding bookworm-backports from $uris"
    printf 'Types: deb\nURIs: %s\nSuites: bookworm-backports\nComponents: main\nSigned-By: %s\n' "$uris" "$signed" > "$bp"
  fi
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  [ ${#missing[@]} -gt 0 ] && apt-get install -y -qq --no-install-recommends "${missing[@]}"
  if [ $mesa_ok = 0 ]; then
    apt-get install -y -qq --no-install-recommends -t bookworm-backports mesa-vulkan-drivers
  fi
}

python_env() {
  local stamp="$VENV/.hanging-stamp"
  local want
  want=$(cat "$LOCK" pyproject.toml | sha256sum | cut -c1-16)
  if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then say "venv up to date"; return; fi
  [ -x "$VENV/bin/python" ] || "$PY" -m venv "$VENV"
  "$VENV/bin/pip" install -q --upgrade pip==25.3
  # torch is pinned exactly (2.13.0) in the lock so pip takes the local CPU wheel.
  "$VENV/bin/pip" install -q -r "$LOCK"
  # sapien drags in non-headless opencv-python; both write cv2/. Keep headless only.
  if "$VENV/bin/pip" show -q opencv-python >/dev/null 2>&1; then
    "$VENV/bin/pip" uninstall -q -y opencv-python
    "$VENV/bin/pip" install -q --force-reinstall --no-deps -r <(grep '^opencv-python-headless==' "$LOCK")
  fi
  "$VENV/bin/pip" install -q --no-deps -e .
  echo "$want" > "$stamp"
  say "venv ready ($VENV)"
}

debian_packages
python_env
