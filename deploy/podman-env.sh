# Sourced by the smoke scripts: make podman able to start containers on this machine.
# Where its defaults cannot (a sandbox: cgroups v1 with an empty v2 hierarchy beside it, which
# crun refuses; no CAP_SYS_RESOURCE to raise the open-file and process limits podman asks
# for), it exports CONTAINERS_CONF with runc and the host's own hard limits, and says so.
# Needs: $1 the base image (pulled if it is not here), and the caller's fail().
podman_env_probe_image=$1
podman image exists "$podman_env_probe_image" || podman pull -q "$podman_env_probe_image" >/dev/null 2>&1 \
    || fail "the base image $podman_env_probe_image is not here and cannot be pulled: make one with deploy/base-image.sh and pass --base localhost/graspd-base:bookworm"
if ! podman_env_err=$(podman run --rm --entrypoint true "$podman_env_probe_image" 2>&1); then
    echo "podman's defaults cannot start a container here: $(echo "$podman_env_err" | tail -1)"
    podman_env_nproc=$(ulimit -Hu)
    podman_env_pid_max=$(cat /proc/sys/kernel/pid_max)
    if [ "$podman_env_nproc" = unlimited ] || [ "$podman_env_nproc" -gt "$podman_env_pid_max" ]; then
        podman_env_nproc=$podman_env_pid_max
    fi
    CONTAINERS_CONF=$(mktemp --suffix=.conf)
    podman_env_conf=$CONTAINERS_CONF  # the caller removes it when done
    export CONTAINERS_CONF
    cat >"$CONTAINERS_CONF" <<CONF
[containers]
default_ulimits = ["nofile=$(ulimit -Hn):$(ulimit -Hn)", "nproc=$podman_env_nproc:$podman_env_nproc"]
[engine]
runtime = "runc"
CONF
    podman_env_err=$(podman run --rm --entrypoint true "$podman_env_probe_image" 2>&1) \
        || fail "no container runs here, with runc and the host's limits either: $podman_env_err"
    echo "so: runc, nofile $(ulimit -Hn) and nproc $podman_env_nproc (the host's hard limits), in $CONTAINERS_CONF"
fi
