# dalek-assets on Kubernetes: values for Dagster's own Helm chart (dagster/dagster; its chart
# version is the Dagster version, 1.13.27). The webserver, the daemon and PostgreSQL come from the
# chart; the code location is this repository's image (Dockerfile) as a user deployment; each run
# is a Kubernetes Job (K8sRunLauncher) from the same image.
#
#   docker build --build-arg EXTRA_PACKAGES="dagster-k8s==0.29.27" \
#       -t registry.example.org/dalek/dalek-assets:0.1.0 .
#   docker push registry.example.org/dalek/dalek-assets:0.1.0
#   kubectl create namespace dalek
#   kubectl -n dalek create secret generic dalek-s3 \
#       --from-literal=AWS_ACCESS_KEY_ID=... --from-literal=AWS_SECRET_ACCESS_KEY=...
#   helm repo add dagster https://dagster-io.github.io/helm && helm repo update
#   helm upgrade --install dalek dagster/dagster --version 1.13.27 -n dalek \
#       -f deploy/helm/values.yaml
#   kubectl -n dalek port-forward svc/dalek-dagster-webserver 3000:80   # the UI on :3000
#   kubectl -n dalek exec deploy/dalek-daemon -- dagster instance concurrency set detector 8
#
# dagster-k8s is not a dependency of dalek-assets (nothing off Kubernetes needs it): the image
# gets it from EXTRA_PACKAGES. The run pods need it only for DALEK_EXECUTOR=k8s (the chart's own
# images, webserver and daemon, carry the K8sRunLauncher). NOT tested here: this machine has no
# Kubernetes and no Docker daemon; the keys follow the chart's documented values.yaml.

# One camera-day run per pod; two ways to go wider than a pod (DALEK_EXECUTOR, below):
#  - in_process (default): the run queue is the parallelism, one pod per camera-day run;
#  - k8s: dagster-k8s's k8s_job_executor, a Kubernetes Job per step. Its run config (Launchpad,
#    or a job's tags) sets the step pods, e.g.
#      execution:
#        config:
#          max_concurrent: 4
#          step_k8s_config:
#            container_config:
#              resources: {requests: {cpu: "4", memory: 6Gi}, limits: {memory: 8Gi}}
#  - dask with DALEK_DASK_ADDRESS=tcp://dalek-dask-scheduler.dalek.svc.cluster.local:8786: the
#    steps on a Dask cluster of the dask-kubernetes operator (deploy/dask/kubernetes.yaml).

dagster-user-deployments:
  enabled: true
  enableSubchart: true
  deployments:
    - name: dalek-assets
      image:
        repository: registry.example.org/dalek/dalek-assets
        tag: "0.1.0"          # a unique tag per build: runs started from it use the same image
        pullPolicy: IfNotPresent
      # `dagster code-server start -m dalek_assets.definitions` on `port` (the chart adds -h/-p),
      # as the image's CMD; `dagsterApiGrpcArgs` (`dagster api grpc`) takes the same arguments.
      codeServerArgs: ["-m", "dalek_assets.definitions"]
      port: 4000
      # the env below also goes to every run pod launched from this code location
      includeConfigInLaunchedRuns:
        enabled: true
      env:
        DALEK_WAREHOUSE: "s3://dalek-warehouse/warehouse"
        DALEK_ARCHIVE: "s3://dalek-archive/archive"
        DALEK_EXECUTOR: "in_process"      # or k8s, or dask (+ DALEK_DASK_ADDRESS)
        AWS_REGION: "us-east-1"
        # AWS_ENDPOINT_URL: "http://minio.storage.svc.cluster.local:9000"   # MinIO / Ceph
      envSecrets:
        - name: dalek-s3        # AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY
      resources:
        requests: {cpu: 250m, memory: 1Gi}
        limits: {memory: 2Gi}

runLauncher:
  type: K8sRunLauncher
  config:
    k8sRunLauncher:
      envSecrets:
        - name: dalek-s3
      # a camera-day run: ~72 min of detection on the CPUs it gets (README, capacity plan)
      runK8sConfig:
        containerConfig:
          resources:
            requests: {cpu: "4", memory: 6Gi}
            limits: {memory: 8Gi}
        jobSpecConfig:
          ttlSecondsAfterFinished: 86400

# The instance's PostgreSQL (runs, event log, data versions, schedules and sensors), from the
# chart; for an external server set enabled: false and postgresqlHost. The chart writes the
# instance's dagster.yaml itself (deploy/dagster-postgres.yaml is the same for a non-K8s host).
postgresql:
  enabled: true
  postgresqlUsername: dagster
  postgresqlPassword: change-me      # or generatePostgresqlPasswordSecret: false + own secret
  postgresqlDatabase: dagster
  service:
    port: 5432

dagsterDaemon:
  enabled: true
  runCoordinator:
    enabled: true
    type: QueuedRunCoordinator
    config:
      queuedRunCoordinator:
        # dagster.yaml allows 2 on the 2-core development machine; a cluster takes more
        maxConcurrentRuns: 16
  runRetries:            # as dagster.yaml: a crashed run worker (lost pod) retried twice
    enabled: true
    maxRetries: 2
    retryOnAssetOrOpFailure: false

dagsterWebserver:
  replicaCount: 1
