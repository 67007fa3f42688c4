# Stateless replicas of `graspd serve`. Sizing (README, Capacity planning): two detections at a
# time per replica (GRASPD_WORKERS 2 on 2 cores); 416-535 MiB resident idle; the memory limit
# also sizes the server's own pixel budgets (half of it in flight at 135 bytes a pixel).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: graspd
spec:
  replicas: 2
  selector:
    matchLabels:
      app: graspd
  strategy:
    rollingUpdate:
      maxUnavailable: 0
      maxSurge: 1
  template:
    metadata:
      labels:
        app: graspd
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "8080"
        prometheus.io/path: /metrics
    spec:
      terminationGracePeriodSeconds: 15
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
      containers:
        - name: graspd
          image: graspd:cpu
          args: ["serve"]
          env:
            - name: GRASPD_WORKERS
              value: "2"
            - name: GRASPD_DEVICE
              value: cpu
            - name: GRASPD_CELLS
              value: /cells
            - name: GRASPD_API_KEY
              valueFrom:
                secretKeyRef:
                  name: graspd-api-key
                  key: api-key
          ports:
            - name: http
              containerPort: 8080
            - name: grpc
              containerPort: 50051
          readinessProbe:
            httpGet:
              path: /readyz
              port: http
            periodSeconds: 5
            failureThreshold: 2
          livenessProbe:
            httpGet:
              path: /healthz
              port: http
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 3
          startupProbe:
            httpGet:
              path: /healthz
              port: http
            periodSeconds: 2
            failureThreshold: 60
          resources:
            requests:
              cpu: "2"
              memory: 1Gi
            limits:
              memory: 4Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: cells
              mountPath: /cells
              readOnly: true
            - name: records
              mountPath: /var/lib/graspd
      volumes:
        - name: cells
          configMap:
            name: graspd-cells
        # Each replica's own pick records (SQLite), lost with the pod: for statistics across
        # replicas and restarts set GRASPD_DATABASE_URL to one PostgreSQL (deploy/kubernetes/README.md).
        - name: records
          emptyDir:
            sizeLimit: 2Gi
