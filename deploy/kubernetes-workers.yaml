# leap workers as a Kubernetes Deployment: scale with `kubectl scale`.
# The coordinator listens on a Service (here `leap-coordinator:7447`), e.g. a pod
# running `coordinator serve --listen tcp/0.0.0.0:7447 --state /state` (the
# long-lived service: its builds come from `coordinator submit JOB.toml --to ...`),
# or `coordinator submit JOB.toml --listen tcp/0.0.0.0:7447 --workers 0`, or a
# zenohd router both sides connect to. Workers need no volume: the job file and
# assets come over the network. `--stay` keeps a worker serving the next build;
# on scale-down Kubernetes sends SIGTERM, and the worker finishes its jobs within
# the grace period (a second signal hands them back).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: leap-workers
spec:
  replicas: 4
  selector:
    matchLabels: { app: leap-worker }
  template:
    metadata:
      labels: { app: leap-worker }
    spec:
      terminationGracePeriodSeconds: 120
      containers:
        - name: worker
          image: leap:0.1.0   # your image with the leap binaries on PATH
          args:
            - worker
            - --connect
            - tcp/leap-coordinator:7447
            - --slots
            - "4"
            - --stay
            - --connect-timeout
            - "600"
          env:
            - name: RUST_LOG
              value: info
          resources:
            requests: { cpu: "4", memory: 4Gi }
            limits: { cpu: "4", memory: 6Gi }
---
apiVersion: v1
kind: Service
metadata:
  name: leap-coordinator
spec:
  selector: { app: leap-coordinator }
  ports:
    - port: 7447
      targetPort: 7447
