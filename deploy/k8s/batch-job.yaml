# Batch forests as an Indexed Job: pod i submits forests/forest-<i>.json to the service
# with `cambium batch` (which polls through replica restarts) and keeps the results in
# its volume. The batch work itself is spread over the cambiumd replicas through Redis.
apiVersion: batch/v1
kind: Job
metadata:
  name: cambium-forests
spec:
  completionMode: Indexed
  completions: 2
  parallelism: 2
  backoffLimit: 4
  template:
    spec:
      restartPolicy: OnFailure
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 999
        runAsGroup: 999
        fsGroup: 999
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: batch
          image: cambium
          command: ["/bin/sh", "-c"]
          args:
            - exec /usr/local/bin/cambium batch /forests/forest-${JOB_COMPLETION_INDEX}.json
              --server http://cambiumd:8080 -o /out/forest-${JOB_COMPLETION_INDEX} --timeout 7200
          # Writes only to /out and /tmp (volumes); the root filesystem is read-only.
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            runAsNonRoot: true
            privileged: false
            capabilities:
              drop: ["ALL"]
            seccompProfile:
              type: RuntimeDefault
          resources:
            requests:
              cpu: 100m
              memory: 256Mi
            limits:
              memory: 2Gi
          volumeMounts:
            - name: forests
              mountPath: /forests
            - name: out
              mountPath: /out
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: forests
          configMap:
            name: cambium-forests
        - name: out
          emptyDir: {}
        - name: tmp
          emptyDir:
            sizeLimit: 256Mi
