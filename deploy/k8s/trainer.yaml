# The fleet trainer: `visc train fleet` (coming with issue 19) once a day. It trains on the
# fleet's stored logs and shards, evaluates against the promoted model on the held-out split,
# gates and publishes signed with the model key (the model server announces the new release),
# and skips the round when too little new data arrived. No Zenoh.
apiVersion: batch/v1
kind: CronJob
metadata:
  name: trainer
  namespace: visc
  labels:
    app.kubernetes.io/name: visc-trainer
    app.kubernetes.io/part-of: visc-fleet
spec:
  schedule: "0 3 * * *"
  timeZone: Etc/UTC
  concurrencyPolicy: Forbid
  startingDeadlineSeconds: 3600
  successfulJobsHistoryLimit: 3
  failedJobsHistoryLimit: 3
  jobTemplate:
    spec:
      backoffLimit: 1
      activeDeadlineSeconds: 72000
      template:
        metadata:
          labels:
            app.kubernetes.io/name: visc-trainer
            app.kubernetes.io/part-of: visc-fleet
        spec:
          restartPolicy: Never
          securityContext:
            runAsNonRoot: true
            runAsUser: 10001
            runAsGroup: 10001
            fsGroup: 10001
            seccompProfile:
              type: RuntimeDefault
          containers:
            - name: trainer
              image: visc-fleet:0.1.0
              # One round per run: the CronJob is the schedule (no --every).
              args: ["train", "fleet", "--model", "radar-flow", "--key", "/etc/visc/keys/model.key"]
              envFrom:
                - configMapRef:
                    name: visc-backend
              env:
                - name: OMP_NUM_THREADS
                  value: "8"
              resources:
                requests:
                  cpu: "8"
                  memory: 16Gi
                limits:
                  memory: 32Gi
              securityContext:
                allowPrivilegeEscalation: false
                readOnlyRootFilesystem: true
                capabilities:
                  drop: ["ALL"]
              volumeMounts:
                - name: settings
                  mountPath: /etc/visc/settings
                  readOnly: true
                - name: keys
                  mountPath: /etc/visc/keys
                  readOnly: true
                - name: cache
                  mountPath: /var/lib/visc
                - name: tmp
                  mountPath: /tmp
          volumes:
            - name: settings
              secret:
                secretName: visc-settings
                defaultMode: 0440
            - name: keys
              secret:
                secretName: visc-model-key
                defaultMode: 0440
            # The bounded local cache of logs and shards, and the run folder.
            - name: cache
              emptyDir:
                sizeLimit: 100Gi
            - name: tmp
              emptyDir: {}
