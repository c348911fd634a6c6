apiVersion: apps/v1
kind: Deployment
metadata:
  name: cambiumd
  labels:
    app.kubernetes.io/name: cambiumd
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: cambiumd
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxUnavailable: 0
      maxSurge: 1
  template:
    metadata:
      labels:
        app.kubernetes.io/name: cambiumd
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "8080"
        prometheus.io/path: /metrics
    spec:
      terminationGracePeriodSeconds: 150   # > --time-budget: requests in flight finish
      securityContext:
        runAsNonRoot: true
        runAsUser: 999
        fsGroup: 999
      containers:
        - name: cambiumd
          image: cambium
          # PID 1 is cambiumd's supervisor: it owns the socket and restarts a crashed or
          # hung serving process inside the pod (the emptyDir caches survive); SIGTERM
          # reaches it alone and is forwarded once (docs/operations.md, "Process model").
          # The liveness probe covers what it cannot: the whole pod wedged.
          args: ["--listen", "0.0.0.0:8080"]
          ports:
            - containerPort: 8080
              name: http
          env:
            - name: CAMBIUM_REDIS
              value: redis://redis:6379
            - name: CAMBIUM_REPLICA
              valueFrom:
                fieldRef:
                  fieldPath: metadata.name
            - name: CAMBIUM_CACHE_DIR
              value: /var/cache/cambium/assets
            - name: CAMBIUM_CACHE_DISK_BYTES
              value: 8GiB
            # PoCL starts one worker thread per hardware thread and does not read the
            # container's CPU quota: give it the CPU limit (rounded up to whole CPUs).
            - name: POCL_MAX_PTHREAD_COUNT
              valueFrom:
                resourceFieldRef:
                  containerName: cambiumd
                  resource: limits.cpu
                  divisor: "1"
            # Per-pod PoCL kernel cache (an emptyDir: compiled once per pod start).
            - name: POCL_CACHE_DIR
              value: /var/cache/cambium/pocl
          resources:
            requests:
              cpu: "2"
              memory: 4Gi
            limits:
              cpu: "2"
              memory: 6Gi
          volumeMounts:
            - name: cache
              mountPath: /var/cache/cambium
          # Kernels build at start (about a second from an empty PoCL cache).
          startupProbe:
            httpGet:
              path: /readyz
              port: http
            periodSeconds: 2
            failureThreshold: 60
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
      volumes:
        - name: cache
          emptyDir:
            sizeLimit: 10Gi
