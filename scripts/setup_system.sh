#!/usr/bin/env bash
# Install the Debian packages pernn needs (idempotent: installed packages are skipped).
#   torcs, libplib-dev      the real TORCS simulator and the plib headers the bridge robot needs
#   postgresql              a server binary for the multi-worker Optuna test (started on 127.0.0.1)
#   dpkg-dev, xz-utils      `apt-get source` and the tarball extraction for the TORCS headers
# Needs root for apt. As a normal user it uses sudo when available; otherwise it prints the
# command for an administrator to run and stops.
set -euo pipefail

PACKAGES=(torcs libplib-dev postgresql dpkg-dev xz-utils g++ make)

missing=()
for pkg in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if ((${#missing[@]} == 0)); then
  echo "setup_system: all Debian packages present (${PACKAGES[*]})"
  exit 0
fi

if ! command -v apt-get >/dev/null 2>&1; then
  echo "setup_system: apt-get not found; install these packages with your system's package manager: ${missing[*]}" >&2
  exit 1
fi

SUDO=()
if [[ $(id -u) -ne 0 ]]; then
  if command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
    SUDO=(sudo)
  else
    echo "setup_system: need root to install: ${missing[*]}" >&2
    echo "  run as root:  apt-get update && apt-get install -y ${missing[*]}" >&2
    echo "  then rerun this command." >&2
    exit 1
  fi
fi

echo "setup_system: installing ${missing[*]}"
"${SUDO[@]}" env DEBIAN_FRONTEND=noninteractive apt-get update -qq
"${SUDO[@]}" env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
