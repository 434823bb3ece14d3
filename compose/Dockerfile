# grn-control image: every service is the `grn` command (router, coordinator, worker, submit, watch, status).
# Build from the repository root (compose does: context "..", dockerfile compose/Dockerfile):
#   docker build -f compose/Dockerfile -t grn-control .
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    NUMBA_CACHE_DIR=/home/grn/.cache/numba \
    GRN_DB=/data/grn.sqlite

# only what the package needs (no .git, results/ or benchmarks/ in the image)
WORKDIR /src
COPY pyproject.toml README.md ./
COPY protocol ./protocol
COPY plants ./plants
COPY models ./models
COPY coordinator ./coordinator
COPY workers ./workers
COPY grn ./grn
RUN pip install . && rm -rf /src

RUN useradd --create-home --uid 10001 grn && mkdir -p /data && chown grn:grn /data
USER grn
# compile the numba rollouts into the image's cache, so a worker starts in about a second
RUN grn warmup

WORKDIR /data
VOLUME ["/data"]
EXPOSE 7447
ENTRYPOINT ["grn"]
CMD ["--help"]
