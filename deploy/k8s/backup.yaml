# Nightly backups of the coordinator's database with `coordinator backup` (VACUUM INTO: a
# consistent copy taken while the coordinator serves), kept as dated files on their own
# volume; the newest $KEEP are kept.
#
# The database volume (db-i2s-coordinator-0) is ReadWriteOnce: it can be mounted by
# several pods only on ONE node. The backup pod therefore has a required pod affinity to
# the coordinator's node, and mounts the volume read-write (reading a WAL-mode SQLite
# database writes its -shm index; both processes then share it on the same node's
# filesystem, as SQLite requires: never do this over NFS). Consequences:
#   - while the coordinator is not running, the job stays Pending and is skipped at its
#     deadline (there is nothing new to back up);
#   - during a backup (seconds to minutes) the volume stays attached to that node, so a
#     coordinator rescheduled elsewhere waits for it;
#   - with ReadWriteOncePod storage this cannot work. Alternatives: a backup loop as a
#     second container in the coordinator's pod (same volume, no affinity needed), or
#     CSI VolumeSnapshots of the volume (SQLite's WAL makes a crash-consistent snapshot
#     a valid database).
# i2s-backups is a separate RWO volume; with a WaitForFirstConsumer storage class it is
# created in the zone of the coordinator's node. Copy the files off-cluster as well
# (e.g. `kubectl cp`), a volume in the same cluster is not a disaster backup.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: i2s-backups
  namespace: i2s-sweep
  labels:
    app.kubernetes.io/part-of: i2s-sweep
spec:
  accessModes: ["ReadWriteOnce"]
  resources:
    requests:
      storage: 50Gi # ~KEEP x the database's size
---
apiVersion: batch/v1
kind: CronJob
metadata:
  name: i2s-backup
  namespace: i2s-sweep
  labels:
    app: i2s-backup
    app.kubernetes.io/part-of: i2s-sweep
spec:
  schedule: "17 3 * * *"
  timeZone: Etc/UTC
  concurrencyPolicy: Forbid # never two copies at once
  startingDeadlineSeconds: 3600
  successfulJobsHistoryLimit: 3
  failedJobsHistoryLimit: 3
  jobTemplate:
    spec:
      backoffLimit: 2
      activeDeadlineSeconds: 3600
      template:
        metadata:
          labels:
            # Not app: i2s-coordinator, or the Service would route clients to this pod.
            app: i2s-backup
            app.kubernetes.io/part-of: i2s-sweep
            i2s-sweep/role: backup # no network access at all (networkpolicy.yaml)
        spec:
          restartPolicy: Never
          automountServiceAccountToken: false
          enableServiceLinks: false
          securityContext:
            runAsNonRoot: true
            runAsUser: 10001 # the image's user (deploy/Dockerfile)
            runAsGroup: 10001
            fsGroup: 10001
            fsGroupChangePolicy: OnRootMismatch
            seccompProfile: { type: RuntimeDefault }
          affinity:
            podAffinity:
              requiredDuringSchedulingIgnoredDuringExecution:
                - labelSelector:
                    matchLabels: { app: i2s-coordinator }
                  topologyKey: kubernetes.io/hostname
          containers:
            - name: backup
              image: i2s-sweep:0.1.0
              imagePullPolicy: IfNotPresent
              env:
                - { name: KEEP, value: "14" }
              # Written as .partial and renamed when complete, so a failed run never
              # leaves a truncated file that looks like a backup.
              command:
                - /bin/bash
                - -c
                - |
                  set -euo pipefail
                  ts=$(date -u +%Y%m%dT%H%M%SZ)
                  rm -f /backups/*.partial
                  coordinator backup --db /var/lib/i2s/i2s-sweep.db --to "/backups/i2s-sweep-$ts.db.partial"
                  mv "/backups/i2s-sweep-$ts.db.partial" "/backups/i2s-sweep-$ts.db"
                  ls -1 /backups/i2s-sweep-*.db | sort | head -n -"$KEEP" | xargs -r rm -f --
                  ls -l /backups
              securityContext:
                runAsNonRoot: true
                runAsUser: 10001
                runAsGroup: 10001
                readOnlyRootFilesystem: true
                allowPrivilegeEscalation: false
                privileged: false
                capabilities: { drop: ["ALL"] }
                seccompProfile: { type: RuntimeDefault }
              resources:
                requests: { cpu: 100m, memory: 128Mi, ephemeral-storage: 64Mi }
                limits: { cpu: "1", memory: 512Mi, ephemeral-storage: 512Mi }
              volumeMounts:
                - { name: db, mountPath: /var/lib/i2s }
                - { name: backups, mountPath: /backups }
                - { name: tmp, mountPath: /tmp }
          volumes:
            - name: db
              persistentVolumeClaim: { claimName: db-i2s-coordinator-0 }
            - name: backups
              persistentVolumeClaim: { claimName: i2s-backups }
            - name: tmp
              emptyDir: { sizeLimit: 256Mi }
