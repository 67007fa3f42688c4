# The graspd service image: HTTP on 8080, gRPC on 50051. It installs the graspd distribution
# (the root pyproject.toml): the service and its one command, `graspd`; no torch, no MuJoCo, no
# training code (that is graspd-training, training/pyproject.toml).
#   docker build -t graspd .                            CPU (onnxruntime)
#   docker build -t graspd:gpu --build-arg VARIANT=gpu .  GPU (onnxruntime-gpu, CUDA provider)
FROM python:3.11-slim

ARG VARIANT=cpu

RUN apt-get update \
    && apt-get install -y --no-install-recommends libusb-1.0-0 libgomp1 \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /app
COPY pyproject.toml README.md ./
COPY service ./service
COPY models ./models
# The README's install command, then (GPU variant) onnxruntime swapped for its CUDA build.
RUN pip install --no-cache-dir . \
    && if [ "$VARIANT" = "gpu" ]; then \
         pip uninstall -y onnxruntime && pip install --no-cache-dir onnxruntime-gpu; \
       elif [ "$VARIANT" != "cpu" ]; then \
         echo "VARIANT must be cpu or gpu, got $VARIANT" >&2; exit 1; \
       fi

ENV GRASPD_MODELS=/app/models
EXPOSE 8080 50051
HEALTHCHECK --interval=10s --timeout=3s --start-period=60s --retries=3 \
    CMD python -c "import urllib.request,sys; urllib.request.urlopen('http://127.0.0.1:8080/readyz', timeout=2)" || exit 1
ENTRYPOINT ["graspd"]
CMD ["serve"]
