# Labelling workers (`visc label --worker`): catalog and store only, no Zenoh. Stateless, so they
# scale freely; the HorizontalPodAutoscaler below follows the queue.
apiVersion: v1
kind: Service
metadata:
  name: labeler-metrics
  namespace: visc
  labels:
    app.kubernetes.io/name: visc-labeler
    app.kubernetes.io/part-of: visc-fleet
spec:
  selector:
    app.kubernetes.io/name: visc-labeler
  ports:
    - name: metrics
      port: 9465
      targetPort: metrics
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: labeler
  namespace: visc
  labels:
    app.kubernetes.io/name: visc-labeler
    app.kubernetes.io/part-of: visc-fleet
spec:
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: visc-labeler
  template:
    metadata:
      labels:
        app.kubernetes.io/name: visc-labeler
        app.kubernetes.io/part-of: visc-fleet
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9465"
        prometheus.io/path: /metrics
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      # SIGTERM stops a worker after the job in hand; a job that outlasts this is killed and
      # claimed again by another worker when its lease (catalog.lease_s) runs out.
      terminationGracePeriodSeconds: 300
      containers:
        - name: labeler
          image: visc-fleet:0.1.0
          args: ["label", "--worker"]
          envFrom:
            - configMapRef:
                name: visc-backend
          env:
            - name: VISC_LABELER__WORKER__METRICS_PORT
              value: "9465"
            - name: VISC_LABELER__WORKER__METRICS_HOST
              value: 0.0.0.0
            - name: OMP_NUM_THREADS
              value: "2"
          ports:
            - name: metrics
              containerPort: 9465
          livenessProbe:
            httpGet:
              path: /healthz
              port: metrics
            initialDelaySeconds: 10
            periodSeconds: 20
          readinessProbe:
            httpGet:
              path: /readyz
              port: metrics
            periodSeconds: 10
          resources:
            requests:
              cpu: "2"
              memory: 2Gi
            limits:
              memory: 6Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: settings
              mountPath: /etc/visc/settings
              readOnly: true
            - name: data
              mountPath: /var/lib/visc
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: settings
          secret:
            secretName: visc-settings
            defaultMode: 0440
        - name: data
          emptyDir:
            sizeLimit: 20Gi
        - name: tmp
          emptyDir: {}
---
# Scale on the queue: visc_labeler_queue_jobs{state="queued"} is the catalog's count of queued
# jobs, which every worker exports (the same number), so the metrics adapter must serve it as an
# External metric aggregated with max(), not sum() (deploy/README.md). AverageValue: one worker
# per 4 queued jobs, between 1 and 16 workers.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: labeler
  namespace: visc
  labels:
    app.kubernetes.io/name: visc-labeler
    app.kubernetes.io/part-of: visc-fleet
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: labeler
  minReplicas: 1
  maxReplicas: 16
  metrics:
    - type: External
      external:
        metric:
          name: visc_labeler_queue_jobs
          selector:
            matchLabels:
              state: queued
        target:
          type: AverageValue
          averageValue: "4"
  behavior:
    scaleUp:
      stabilizationWindowSeconds: 60
    scaleDown:
      # A worker's job takes minutes: wait before taking workers away.
      stabilizationWindowSeconds: 600
