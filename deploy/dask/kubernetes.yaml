# A Dask cluster on Kubernetes for dalek-assets, managed by the dask-kubernetes operator
# (https://kubernetes.dask.org; install it once:
#   helm install --repo https://helm.dask.org --create-namespace -n dask-operator \
#       --generate-name dask-kubernetes-operator
# ), then
#   kubectl -n dalek apply -f deploy/dask/kubernetes.yaml
# and in deploy/helm/values.yaml: DALEK_EXECUTOR=dask and
#   DALEK_DASK_ADDRESS=tcp://dalek-dask-scheduler.dalek.svc.cluster.local:8786
# The workers are this repository's image (Dockerfile), so they load the same code location.
# Scale: kubectl -n dalek scale daskworkergroup dalek-dask-default --replicas 8
#
# Not dagster-dask's `kube` cluster type: that imports dask_kubernetes.KubeCluster, the classic
# implementation dask-kubernetes removed in 2024 (its PR #890). dalek_assets.executors maps
# `kube` to the operator's KubeCluster (a cluster per run), but a standing DaskCluster, as here,
# serves every run without a cluster start each. NOT tested here (no Kubernetes on this machine).
apiVersion: kubernetes.dask.org/v1
kind: DaskCluster
metadata:
  name: dalek-dask
spec:
  worker:
    replicas: 4
    spec:
      containers:
        - name: worker
          image: registry.example.org/dalek/dalek-assets:0.1.0
          args: [dask, worker, --name, $(DASK_WORKER_NAME), --dashboard, --dashboard-address,
                 "8788", --nthreads, "1", --memory-limit, 6GB]
          env:
            - {name: DALEK_EXECUTOR, value: dask}
            - {name: DALEK_WAREHOUSE, value: "s3://dalek-warehouse/warehouse"}
            - {name: DALEK_ARCHIVE, value: "s3://dalek-archive/archive"}
            - {name: DAGSTER_HOME, value: /opt/dagster/dagster_home}
            # each worker rebuilds the instance (deploy/dagster-postgres.yaml) for its step: it
            # needs the PostgreSQL connection as the webserver and daemon have it
            - {name: DAGSTER_PG_HOST, value: dagster-postgresql}
            - {name: DAGSTER_PG_PORT, value: "5432"}
            - {name: DAGSTER_PG_USER, value: dagster}
            - {name: DAGSTER_PG_DB, value: dagster}
            - name: DAGSTER_PG_PASSWORD
              valueFrom:
                secretKeyRef: {name: dagster-postgresql-secret, key: postgresql-password}
          envFrom:
            - secretRef: {name: dalek-s3}
          resources:
            requests: {cpu: "4", memory: 6Gi}
            limits: {memory: 7Gi}
          ports:
            - {name: http-dashboard, containerPort: 8788, protocol: TCP}
  scheduler:
    spec:
      containers:
        - name: scheduler
          image: registry.example.org/dalek/dalek-assets:0.1.0
          args: [dask, scheduler]
          ports:
            - {name: tcp-comm, containerPort: 8786, protocol: TCP}
            - {name: http-dashboard, containerPort: 8787, protocol: TCP}
          readinessProbe:
            httpGet: {port: http-dashboard, path: /health}
            initialDelaySeconds: 5
            periodSeconds: 10
    service:
      type: ClusterIP
      selector:
        dask.org/cluster-name: dalek-dask
        dask.org/component: scheduler
      ports:
        - {name: tcp-comm, protocol: TCP, port: 8786, targetPort: tcp-comm}
        - {name: http-dashboard, protocol: TCP, port: 8787, targetPort: http-dashboard}
