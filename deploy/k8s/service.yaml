apiVersion: v1
kind: Service
metadata:
  name: cambiumd
  labels:
    app.kubernetes.io/name: cambiumd
spec:
  selector:
    app.kubernetes.io/name: cambiumd
  ports:
    - name: http
      port: 8080
      targetPort: http
