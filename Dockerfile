# The graspd service image: HTTP on 8080, gRPC on 50051. It installs the graspd distribution
# (the root pyproject.toml): the service and its one command, `graspd`; no torch, no MuJoCo, no
# training code (that is graspd-training, training/pyproject.toml).
#   docker build -t graspd .                              CPU (onnxruntime)
#   docker build -t graspd:gpu --build-arg VARIANT=gpu .  GPU (onnxruntime-gpu with its CUDA and
#                                                         cuDNN runtime wheels from PyPI)
# BASE: any Debian image with python3 >= 3.11 and its venv module; where no registry is
# reachable, deploy/base-image.sh makes one from Debian's packages (deploy/README.md).
ARG BASE=python:3.11-slim
FROM ${BASE}

ARG VARIANT=cpu

RUN apt-get update \
    && apt-get install -y --no-install-recommends libusb-1.0-0 libgomp1 libegl1 libgl1 \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /app
COPY pyproject.toml README.md ./
COPY service ./service
COPY models ./models
# The README's install command in a venv (with the PostgreSQL driver for --database-url), then (GPU variant) onnxruntime swapped for its CUDA
# build of the same version, with the CUDA and cuDNN libraries it loads (its pip extras).
RUN python3 -m venv /opt/graspd \
    && . /opt/graspd/bin/activate \
    && pip install --no-cache-dir ".[postgres]" \
    && if [ "$VARIANT" = "gpu" ]; then \
         ort=$(python -c "import importlib.metadata as m; print(m.version('onnxruntime'))") \
         && pip uninstall -y onnxruntime \
         && pip install --no-cache-dir "onnxruntime-gpu[cuda,cudnn]==$ort"; \
       elif [ "$VARIANT" != "cpu" ]; then \
         echo "VARIANT must be cpu or gpu, got $VARIANT" >&2; exit 1; \
       fi

# Not root: the same numeric user the Kubernetes manifests name (runAsUser 10001).
# Its pick records (SQLite) in a volume of its own: the root file system may be read-only.
RUN useradd --system --uid 10001 --user-group --no-create-home graspd \
    && mkdir -p /var/lib/graspd && chown 10001:10001 /var/lib/graspd
USER 10001:10001
VOLUME /var/lib/graspd

ENV PATH=/opt/graspd/bin:$PATH \
    GRASPD_MODELS=/app/models \
    GRASPD_DATA_DIR=/var/lib/graspd
EXPOSE 8080 50051
STOPSIGNAL SIGTERM
HEALTHCHECK --interval=10s --timeout=3s --start-period=60s --retries=3 \
    CMD python -c "import urllib.request,sys; urllib.request.urlopen('http://127.0.0.1:8080/readyz', timeout=2)" || exit 1
ENTRYPOINT ["graspd"]
CMD ["serve"]
