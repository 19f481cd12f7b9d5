# Workers: scale freely; each leases jobs sized to its threads. SIGTERM makes a worker
# stop leasing and finish (or release) what it holds within the grace period.
# Workers hold no listening port, so they have no probes and no Service; a worker that
# stops heartbeating loses its leases to the coordinator's lease expiry.
#
# Secrets (not committed; deploy/make-secrets.sh creates the files and prints these):
#   kubectl -n i2s-sweep create secret generic i2s-worker-token --from-file=token=deploy/secrets/worker.token
#   kubectl -n i2s-sweep create secret generic i2s-worker-tls --type=kubernetes.io/tls \
#     --from-file=tls.crt=deploy/secrets/worker.crt --from-file=tls.key=deploy/secrets/worker.key \
#     --from-file=ca.crt=deploy/secrets/ca.crt
# tls.crt/tls.key: the worker's client certificate (mTLS); ca.crt verifies the coordinator.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: i2s-worker
  namespace: i2s-sweep
  labels:
    app: i2s-worker
    app.kubernetes.io/part-of: i2s-sweep
spec:
  replicas: 4
  selector:
    matchLabels: { app: i2s-worker }
  template:
    metadata:
      labels:
        app: i2s-worker
        app.kubernetes.io/part-of: i2s-sweep
        i2s-sweep/role: worker # the coordinator's NetworkPolicy admits this label
    spec:
      automountServiceAccountToken: false # it never talks to the Kubernetes API
      enableServiceLinks: false
      terminationGracePeriodSeconds: 120 # time to finish or release leased jobs
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001 # the image's user (deploy/Dockerfile)
        runAsGroup: 10001
        fsGroup: 10001 # makes the Secrets (0440) and emptyDirs accessible to 10001
        seccompProfile: { type: RuntimeDefault }
      containers:
        - name: worker
          image: i2s-sweep:0.1.0
          imagePullPolicy: IfNotPresent
          args: ["worker"]
          env:
            - { name: I2S_COORDINATOR, value: "https://i2s-coordinator:7070" }
            - { name: I2S_TLS_DOMAIN, value: i2s-coordinator }
            - { name: I2S_TLS_CA, value: /etc/i2s/tls/ca.crt }
            - { name: I2S_TLS_CERT, value: /etc/i2s/tls/tls.crt }
            - { name: I2S_TLS_KEY, value: /etc/i2s/tls/tls.key }
            - { name: I2S_TOKEN_FILE, value: /etc/i2s/token/token }
            - { name: I2S_CACHE_DIR, value: /var/cache/i2s }
            # One job per core of the CPU limit, kept in step with it.
            - name: I2S_THREADS
              valueFrom:
                resourceFieldRef: { containerName: worker, resource: limits.cpu, divisor: "1" }
            - name: I2S_WORKER_NAME
              valueFrom:
                fieldRef: { fieldPath: metadata.name }
          securityContext:
            runAsNonRoot: true
            runAsUser: 10001
            runAsGroup: 10001
            readOnlyRootFilesystem: true # writes go only to /tmp and the cache
            allowPrivilegeEscalation: false
            privileged: false
            capabilities: { drop: ["ALL"] }
            seccompProfile: { type: RuntimeDefault }
          resources:
            # requests = limits for CPU: the pipeline is CPU-bound and each thread runs a job.
            requests: { cpu: "2", memory: 1Gi, ephemeral-storage: 256Mi }
            limits: { cpu: "2", memory: 2Gi, ephemeral-storage: 2Gi }
          volumeMounts:
            - { name: tmp, mountPath: /tmp }
            - { name: cache, mountPath: /var/cache/i2s } # input files fetched by content hash
            - { name: token, mountPath: /etc/i2s/token, readOnly: true }
            - { name: tls, mountPath: /etc/i2s/tls, readOnly: true }
      volumes:
        - name: tmp
          emptyDir: { sizeLimit: 256Mi }
        - name: cache
          emptyDir: { sizeLimit: 1Gi }
        - name: token
          secret: { secretName: i2s-worker-token, defaultMode: 0440 }
        - name: tls
          secret: { secretName: i2s-worker-tls, defaultMode: 0440 }
