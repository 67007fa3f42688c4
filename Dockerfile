# The graspd service image: no torch, no training code needed at run time.
FROM python:3.11-slim

RUN apt-get update \
    && apt-get install -y --no-install-recommends libusb-1.0-0 libgomp1 \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /app
COPY pyproject.toml README.md ./
COPY service ./service
RUN pip install --no-cache-dir .

# Until the server lands (`graspd serve`), the image runs the preprocessing job on its sample.
ENTRYPOINT ["graspd"]
CMD ["preprocess"]
