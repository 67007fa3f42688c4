#!/usr/bin/env bash
# A base image for the Dockerfile's BASE made from Debian's own packages, for a machine that
# reaches Debian's mirror and PyPI but no registry of container images: debootstrap of bookworm
# with python3 and its venv module, this machine's local CA certificates added the Debian way
# (so that pip inside the build trusts what this machine trusts), imported into podman.
#   deploy/base-image.sh [TAG]        (as root; needs debootstrap and podman)
set -euo pipefail
tag=${1:-localhost/graspd-base:bookworm}
mirror=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
root=$(mktemp -d)
trap 'rm -rf "$root"' EXIT

debootstrap --variant=minbase --include=python3,python3-venv,ca-certificates \
    bookworm "$root" "$mirror" >/dev/null
if compgen -G "/usr/local/share/ca-certificates/*.crt" >/dev/null; then
    cp /usr/local/share/ca-certificates/*.crt "$root/usr/local/share/ca-certificates/"
    chroot "$root" update-ca-certificates >/dev/null 2>&1
fi
rm -rf "$root"/var/cache/apt/archives/*.deb "$root"/var/lib/apt/lists/*
tar -C "$root" -c . | podman import --quiet --change 'CMD ["/bin/bash"]' - "$tag" >/dev/null
echo "$tag: $(podman image inspect "$tag" --format '{{.Size}}' | awk '{printf "%.0f MB", $1/1e6}')"
