#!/usr/bin/env bash
# The image, built and run here: build it, run it, wait for /readyz, send the bundled sample
# over HTTP and gRPC from the host, check that the grasps equal those of the same commit served
# outside the container, stop it with SIGTERM and check its exit. Prints what it measured and
# ends with "smoke: ok"; any failed check ends it with "smoke: FAILED ..." and exit status 1.
#
#   deploy/smoke.sh [--base IMAGE] [--variant cpu|gpu] [--tag TAG]
#
# Needs podman (as root) and, on the host, `graspd` on PATH (the README's install: the client,
# and the reference server). --variant gpu on a machine without a GPU checks what it can: the
# image builds, `--device cuda` is refused with its reason, and `--device auto` serves on the
# CPU. Where podman's defaults cannot start a container (a sandbox: cgroups v1 with an empty
# v2 hierarchy beside it; no CAP_SYS_RESOURCE), deploy/podman-env.sh says so and uses runc
# with the host's own limits.
set -euo pipefail

base=python:3.11-slim
variant=cpu
tag=
while [ $# -gt 0 ]; do
    case $1 in
        --base) base=$2; shift 2 ;;
        --variant) variant=$2; shift 2 ;;
        --tag) tag=$2; shift 2 ;;
        *) echo "usage: $0 [--base IMAGE] [--variant cpu|gpu] [--tag TAG]" >&2; exit 2 ;;
    esac
done
tag=${tag:-localhost/graspd:$variant}
root=$(cd "$(dirname "$0")/.." && pwd)
work=$(mktemp -d)
name=graspd-smoke-$$
host_pid=

fail() { echo "smoke: FAILED: $*"; exit 1; }
cleanup() {
    podman rm -f -v "$name" >/dev/null 2>&1 || true
    [ -n "$host_pid" ] && kill "$host_pid" 2>/dev/null || true
    rm -rf "$work" "${podman_env_conf:-}"
}
trap cleanup EXIT
now() { date +%s.%N; }
since() { python3 -c "import sys; print(f'{float(sys.argv[2]) - float(sys.argv[1]):.1f}')" "$1" "$(now)"; }
free_port() { python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
ready() { python3 -c 'import sys, urllib.request; urllib.request.urlopen(sys.argv[1] + "/readyz", timeout=2)' "$1" 2>/dev/null; }
wait_ready() {  # URL SECONDS
    local deadline=$(($(date +%s) + $2))
    until ready "$1"; do
        [ "$(date +%s)" -lt "$deadline" ] || return 1
        sleep 0.5
    done
}

command -v podman >/dev/null || fail "podman not found (apt-get install podman)"
command -v graspd >/dev/null || fail "graspd not on PATH (the README's install, then . .venv/bin/activate)"

. "$root/deploy/podman-env.sh" "$base"

t0=$(now)
podman build --format docker --build-arg "BASE=$base" \
    --build-arg "VARIANT=$variant" -t "$tag" "$root" >"$work/build.log" 2>&1 \
    || { tail -20 "$work/build.log"; fail "the image did not build (log above)"; }
echo "built: $tag from $base in $(since "$t0") s"
echo "image size: $(podman image inspect "$tag" --format '{{.Size}}' | awk '{printf "%.0f MB", $1 / 1e6}')"
onnxruntime=$(podman run --rm --entrypoint python "$tag" -c \
    "import onnxruntime as o; print(o.__version__, o.get_available_providers())")
echo "in the image: onnxruntime $onnxruntime"

if [ "$variant" = gpu ]; then
    if podman run --rm "$tag" serve --device cuda >"$work/cuda.log" 2>&1; then
        echo "serve --device cuda started: a GPU is usable here"
    else
        grep -q "could not start its CUDA provider" "$work/cuda.log" \
            || { tail -5 "$work/cuda.log"; fail "serve --device cuda failed without saying why CUDA is unusable"; }
        echo "serve --device cuda, no GPU here: refused ($(grep -o 'device cuda asked for[^(]*' "$work/cuda.log" | head -1))"
    fi
fi

t0=$(now)
# As deploy/kubernetes runs it: not root, read-only root file system, no capabilities.
# Its pick records go to the image's VOLUME /var/lib/graspd (an anonymous volume here).
podman run -d --name "$name" --read-only --cap-drop ALL --security-opt no-new-privileges \
    -p 127.0.0.1::8080 -p 127.0.0.1::50051 "$tag" >/dev/null
http=http://$(podman port "$name" 8080)
grpc=grpc://$(podman port "$name" 50051)
wait_ready "$http" 180 || { podman logs "$name" 2>&1 | tail -20; fail "not ready within 180 s (log above)"; }
echo "ready: $(since "$t0") s from podman run to /readyz (models loaded, warmed up on the sample)"
echo "runs as: uid $(podman exec "$name" id -u), read-only root file system, no capabilities"
podman logs "$name" 2>&1 | grep -o -E '"message": "(loaded model|CUDA provider could not start)[^}]*' \
    | sed 's/^/log: /' || true
podman healthcheck run "$name" >/dev/null 2>&1 && echo "health check: healthy" || fail "the image's health check failed"

graspd detect --url "$http" --json >"$work/container-http.json" || fail "detect over HTTP failed"
graspd detect --url "$grpc" --json >"$work/container-grpc.json" || fail "detect over gRPC failed"

# The same commit outside the container: the host's graspd on the same models.
port_http=$(free_port) port_grpc=$(free_port)
graspd serve --models "$root/models" --http-port "$port_http" --grpc-port "$port_grpc" \
    --data-dir "$work/host-records" >"$work/host.log" 2>&1 &
host_pid=$!
wait_ready "http://127.0.0.1:$port_http" 180 || { tail -20 "$work/host.log"; fail "the host's server did not start"; }
graspd detect --url "http://127.0.0.1:$port_http" --json >"$work/host-http.json"
kill "$host_pid"; wait "$host_pid" 2>/dev/null || true; host_pid=

python3 - "$work" <<'EOF' || fail "the container's grasps differ from the host's (above)"
import json, sys
from pathlib import Path

work = Path(sys.argv[1])
def grasps(name):
    answer = json.loads((work / f"{name}.json").read_text())
    return [
        (g["end_effector"], g["rank"], g["score"], g["poses"]["world"]["position"],
         g["poses"]["world"]["orientation"], g.get("width_m"), g.get("angle_index"))
        for g in answer["grasps"]
    ]
def differ(a, b):
    """Largest difference in score and in position (m); None where the lists do not match."""
    if len(a) != len(b) or any(x[:2] != y[:2] or x[5:] != y[5:] for x, y in zip(a, b)):
        return None
    score = max((abs(x[2] - y[2]) for x, y in zip(a, b)), default=0.0)
    place = max((abs(x[3][k] - y[3][k]) for x, y in zip(a, b) for k in "xyz"), default=0.0)
    return score, place
host, http, grpc = grasps("host-http"), grasps("container-http"), grasps("container-grpc")
ok = bool(host)
for label, a, b in (("container HTTP vs host HTTP", http, host), ("container gRPC vs container HTTP", grpc, http)):
    d = differ(a, b)
    if d is None or d[0] > 1e-4 or d[1] > 1e-4:
        ok = False
        print(f"{label}: {len(a)} against {len(b)} grasps, differences {d}")
    else:
        print(f"same grasps, {label}: {len(a)} grasps, largest difference score {d[0]:.1e}, position {d[1]:.1e} m")
sys.exit(0 if ok else 1)
EOF

# Pick feedback into the container's records (its data volume on the read-only file system).
request_id=$(python3 -c 'import json, sys; print(json.load(open(sys.argv[1]))["request_id"])' "$work/container-http.json")
graspd feedback "$request_id" 1 picked --url "$http" >/dev/null || fail "feedback to the container failed"
python3 - "$http" "$request_id" <<'EOF' || fail "the container's statistics or console do not show the report (above)"
import json, sys, urllib.request
http, request_id = sys.argv[1:]
rows = json.load(urllib.request.urlopen(f"{http}/v1/stats"))["rows"]
page = urllib.request.urlopen(f"{http}/console/requests/{request_id}").read().decode()
picked = sum(r["picked"] for r in rows)
shown = '<td class="reported">picked</td>' in page
print(f"feedback: request {request_id} rank 1 picked, counted in /v1/stats ({picked} picked); its console page shows it: {shown}")
sys.exit(0 if picked == 1 and shown else 1)
EOF

t0=$(now)
stop_err=$(podman stop --time 15 "$name" 2>&1 >/dev/null) || true
code=$(podman inspect "$name" --format '{{.State.ExitCode}}')
case $stop_err in *SIGKILL*) fail "SIGTERM did not stop it within 15 s: $stop_err" ;; esac
[ "$code" = 0 ] || { podman logs "$name" 2>&1 | tail -5; fail "exit status $code after SIGTERM"; }
echo "stopped: SIGTERM, exit status 0 after $(since "$t0") s"
echo "smoke: ok"
