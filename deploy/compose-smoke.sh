#!/usr/bin/env bash
# deploy/docker-compose.yml brought up here in its CPU profile with podman-compose: built, up,
# its health check healthy, the bundled sample detected with the API key, then down. Ends with
# "compose: ok", or "compose: FAILED ..." and exit status 1. Uses ports 8080 and 50051.
#
#   deploy/compose-smoke.sh [--base IMAGE]
#
# Needs podman, podman-compose (pip install podman-compose) and `graspd` on PATH (the client).
set -euo pipefail

base=python:3.11-slim
[ "${1:-}" = --base ] && base=$2
root=$(cd "$(dirname "$0")/.." && pwd)
project=graspd-smoke
container=${project}_graspd-cpu_1
key=smoke-$$-$RANDOM
compose=(podman-compose -p "$project" -f "$root/deploy/docker-compose.yml" --profile cpu)
log=$(mktemp)

fail() { echo "compose: FAILED: $*"; exit 1; }
cleanup() {
    GRASPD_API_KEY=$key "${compose[@]}" down >/dev/null 2>&1 || true
    rm -f "$log" "${podman_env_conf:-}"
}
trap cleanup EXIT

command -v podman-compose >/dev/null || fail "podman-compose not found (pip install podman-compose)"
command -v graspd >/dev/null || fail "graspd not on PATH (the README's install)"
. "$root/deploy/podman-env.sh" "$base"
export GRASPD_BASE=$base

start=$(date +%s)
GRASPD_API_KEY=$key "${compose[@]}" up -d --build >"$log" 2>&1 || { tail -20 "$log"; fail "up failed"; }
echo "up: $(podman-compose --version | head -1), profile cpu, container $container"
until podman healthcheck run "$container" >/dev/null 2>&1; do
    [ $(($(date +%s) - start)) -lt 300 ] || { podman logs "$container" 2>&1 | tail -20; fail "not healthy within 300 s"; }
    sleep 1
done
echo "health check: healthy $(($(date +%s) - start)) s after up (the build included)"
echo "restart policy: $(podman inspect "$container" --format '{{.HostConfig.RestartPolicy.Name}}')"
refusal=$(graspd detect --url http://127.0.0.1:8080 2>&1 >/dev/null) \
    && fail "a request without the API key was answered"
case $refusal in
    *"API key"*) echo "without the key: refused (${refusal#error: })" ;;
    *) fail "a request without the API key failed, but not for the key: $refusal" ;;
esac
answer=$(graspd detect --url http://127.0.0.1:8080 --api-key "$key" --json) || fail "detect failed"
echo "detect over HTTP: $(echo "$answer" | python3 -c 'import json, sys; print(len(json.load(sys.stdin)["grasps"]))') grasps"
graspd detect --url grpc://127.0.0.1:50051 --api-key "$key" >/dev/null || fail "detect over gRPC failed"
echo "detect over gRPC: answered"
GRASPD_API_KEY=$key "${compose[@]}" down >"$log" 2>&1 || { tail -20 "$log"; fail "down failed"; }
podman container exists "$container" && fail "the container is still there after down"
echo "down: removed"
echo "compose: ok"
