# The daemon's in-cluster address: ibpt-daemon.ibpt.svc. Port "http" (7070)
# is the client API (ibpt --daemon http://ibpt-daemon.ibpt.svc:7070), port
# "workers" (7071) is where ibpt-worker connects. ClusterIP only: reach the
# API from outside with `kubectl -n ibpt port-forward svc/ibpt-daemon 7070`
# or an Ingress of your own. Every route but /healthz needs a bearer token
# (k8s/README.md, Tokens); an Ingress beyond the cluster should add TLS.
apiVersion: v1
kind: Service
metadata:
  name: ibpt-daemon
  namespace: ibpt
  labels:
    app.kubernetes.io/name: ibpt-daemon
    app.kubernetes.io/part-of: ibpt
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: ibpt-daemon
  ports:
    - name: http
      port: 7070
      targetPort: http
      protocol: TCP
    - name: workers
      port: 7071
      targetPort: workers
      protocol: TCP
