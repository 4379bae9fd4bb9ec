# The dalek-assets code location as a container image (issue 13, item 3): the Dagster gRPC code
# server of `dalek_assets.definitions` on port 4000, for Dagster's Helm chart (user deployments,
# deploy/helm/values.yaml), its K8sRunLauncher run pods, and Dask workers on Kubernetes.
#
#   docker build -t dalek-assets .                      # in the repository root
#   docker build --build-arg EXTRA_PACKAGES="dagster-k8s==0.29.27" -t dalek-assets:k8s .
#   docker run --rm -p 4000:4000 -e DALEK_WAREHOUSE=s3://... -e DALEK_ARCHIVE=s3://... dalek-assets
#
# The runtime dependencies only (no dev extra, no torch: training never runs here). dagster-k8s
# is added by EXTRA_PACKAGES for the Kubernetes run launcher / k8s_job_executor (DALEK_EXECUTOR=k8s).
FROM python:3.11-slim

ARG EXTRA_PACKAGES=""
ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    DAGSTER_HOME=/opt/dagster/dagster_home

# libgomp1: OpenMP runtime that some onnxruntime / scipy wheels load; the rest comes in wheels
# (opencv-python-headless bundles its FFmpeg).
RUN apt-get update \
    && apt-get install -y --no-install-recommends libgomp1 \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/dalek
COPY pyproject.toml README.md ./
COPY dalek_assets ./dalek_assets
RUN pip install . ${EXTRA_PACKAGES} \
    && useradd --create-home --uid 1000 dalek \
    && mkdir -p "${DAGSTER_HOME}" && chown dalek "${DAGSTER_HOME}"

# Not the source tree: the package is installed, so nothing here is the project root and the
# default archive/warehouse would be ./data under the working folder; set DALEK_ARCHIVE and
# DALEK_WAREHOUSE (s3://...) instead.
WORKDIR /home/dalek
USER dalek
EXPOSE 4000
CMD ["dagster", "code-server", "start", "-h", "0.0.0.0", "-p", "4000", \
     "-m", "dalek_assets.definitions"]
