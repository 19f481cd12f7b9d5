# The coordinator: one replica only (it is the single SQLite writer), with its database on
# a persistent volume. A StatefulSet, not a Deployment: on an update it stops the old pod
# before starting the new one, so two coordinators never open the database at once.
#
# Secrets (not committed; deploy/make-secrets.sh creates the files and prints these):
#   kubectl -n i2s-sweep create secret generic i2s-coordinator-tokens --from-file=tokens=deploy/secrets/tokens
#   kubectl -n i2s-sweep create secret generic i2s-coordinator-tls --type=kubernetes.io/tls \
#     --from-file=tls.crt=deploy/secrets/coordinator.crt --from-file=tls.key=deploy/secrets/coordinator.key \
#     --from-file=ca.crt=deploy/secrets/ca.crt
# `tokens` holds lines `worker <token>` and `client <token>`; ca.crt is the CA that signed
# the workers' and clients' certificates (--client-ca: client certificates are mandatory).
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: i2s-coordinator
  namespace: i2s-sweep
  labels:
    app: i2s-coordinator
    app.kubernetes.io/part-of: i2s-sweep
spec:
  serviceName: i2s-coordinator
  replicas: 1 # never more: one writer per SQLite database
  # Deleting the StatefulSet never deletes the database's volume.
  persistentVolumeClaimRetentionPolicy:
    whenDeleted: Retain
    whenScaled: Retain
  selector:
    matchLabels: { app: i2s-coordinator }
  template:
    metadata:
      labels:
        app: i2s-coordinator
        app.kubernetes.io/part-of: i2s-sweep
        i2s-sweep/role: coordinator
    spec:
      automountServiceAccountToken: false # it never talks to the Kubernetes API
      enableServiceLinks: false
      terminationGracePeriodSeconds: 60
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001 # the image's user (deploy/Dockerfile)
        runAsGroup: 10001
        # Volumes (the database PVC, Secrets) are made group-readable/writable for 10001;
        # without it a Secret mounted 0440 root:root would be unreadable to the user.
        fsGroup: 10001
        fsGroupChangePolicy: OnRootMismatch # no recursive chown of a large volume at each start
        seccompProfile: { type: RuntimeDefault }
      containers:
        - name: coordinator
          image: i2s-sweep:0.1.0
          imagePullPolicy: IfNotPresent
          args:
            - coordinator
            - serve
            - --db
            - /var/lib/i2s/i2s-sweep.db
            - --listen
            - 0.0.0.0:7070
            # Plaintext, health service only: kubelet's gRPC probes cannot speak TLS.
            - --health-listen
            - 0.0.0.0:7071
            - --token-file
            - /etc/i2s/tokens/tokens
            - --tls-cert
            - /etc/i2s/tls/tls.crt
            - --tls-key
            - /etc/i2s/tls/tls.key
            - --client-ca
            - /etc/i2s/tls/ca.crt
          ports:
            - { name: grpc, containerPort: 7070, protocol: TCP }
            - { name: health, containerPort: 7071, protocol: TCP }
          securityContext:
            runAsNonRoot: true
            runAsUser: 10001
            runAsGroup: 10001
            readOnlyRootFilesystem: true # writes go only to the volumes below
            allowPrivilegeEscalation: false
            privileged: false
            capabilities: { drop: ["ALL"] }
            seccompProfile: { type: RuntimeDefault }
          resources:
            requests: { cpu: 250m, memory: 256Mi, ephemeral-storage: 64Mi }
            # The queue is I/O-bound; the report over a 100,000-job study takes ~1 s of one
            # core. A memory kill is safe (SQLite is crash-safe) but tune to your studies.
            limits: { cpu: "2", memory: 2Gi, ephemeral-storage: 512Mi }
          # Migrations of a large database may take a while at start: allow 5 min.
          startupProbe:
            grpc: { port: 7071, service: i2s.v1.Coordinator }
            periodSeconds: 5
            failureThreshold: 60
          readinessProbe:
            grpc: { port: 7071, service: i2s.v1.Coordinator }
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 3
          livenessProbe:
            grpc: { port: 7071 } # service "": the server as a whole
            periodSeconds: 20
            timeoutSeconds: 5
            failureThreshold: 3
          volumeMounts:
            - { name: db, mountPath: /var/lib/i2s }
            - { name: tmp, mountPath: /tmp } # SQLite's temporary files
            - { name: tokens, mountPath: /etc/i2s/tokens, readOnly: true }
            - { name: tls, mountPath: /etc/i2s/tls, readOnly: true }
      volumes:
        - name: tmp
          emptyDir: { sizeLimit: 256Mi }
        - name: tokens
          secret: { secretName: i2s-coordinator-tokens, defaultMode: 0440 }
        - name: tls
          secret: { secretName: i2s-coordinator-tls, defaultMode: 0440 }
  # The claim is named db-i2s-coordinator-0; backup.yaml mounts it.
  volumeClaimTemplates:
    - metadata:
        name: db
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 10Gi
---
# Cluster-internal only (ClusterIP): workers and clients in this namespace reach
# https://i2s-coordinator:7070. From a workstation use
#   kubectl -n i2s-sweep port-forward svc/i2s-coordinator 7070:7070
# (the certificate also names localhost). The health port is not part of the Service:
# kubelet probes the pod directly.
apiVersion: v1
kind: Service
metadata:
  name: i2s-coordinator
  namespace: i2s-sweep
  labels:
    app: i2s-coordinator
    app.kubernetes.io/part-of: i2s-sweep
spec:
  type: ClusterIP
  selector: { app: i2s-coordinator }
  ports:
    - { name: grpc, port: 7070, targetPort: grpc, protocol: TCP }
