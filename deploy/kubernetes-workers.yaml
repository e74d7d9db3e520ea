# leap workers as a Kubernetes Deployment: scale with `kubectl scale`.
# The coordinator listens on a Service (here `leap-coordinator:7447`), e.g. a pod
# running `coordinator serve --listen tls/0.0.0.0:7447 --tls /tls --state /state`
# (the long-lived service: its builds come from `coordinator submit JOB.toml
# --to ...`), or `coordinator submit JOB.toml --listen tls/0.0.0.0:7447 --tls /tls
# --workers 0`. Its certificate names the Service (`coordinator certs issue ca
# coord --role coordinator --host leap-coordinator`). The workers' identity is a
# Secret made from `coordinator certs issue ca workers --role worker`:
#   kubectl create secret generic leap-worker-tls --from-file=ca/workers Workers need no volume: the job file and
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
            - tls/leap-coordinator:7447
            - --tls
            - /tls
            - --slots
            - "4"
            - --stay
            - --connect-timeout
            - "600"
          env:
            - name: RUST_LOG
              value: info
          volumeMounts:
            - name: tls
              mountPath: /tls
              readOnly: true
          resources:
            requests: { cpu: "4", memory: 4Gi }
            limits: { cpu: "4", memory: 6Gi }
      volumes:
        - name: tls
          secret:
            secretName: leap-worker-tls
            defaultMode: 0400   # key.pem must be private: the worker refuses others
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
