# The coordinator: one replica (it owns its data directory), as a StatefulSet
# so that an update never runs two pods on the same volume. Its data (jobs,
# images) is on a PersistentVolumeClaim made from volumeClaimTemplates
# (data-ibpt-daemon-0, 10 GiB, the cluster's default StorageClass).
# Image: ibpt:latest is a placeholder; push the image built from
# deploy/container/Containerfile to your registry and put its name here.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: ibpt-daemon
  namespace: ibpt
  labels:
    app.kubernetes.io/name: ibpt-daemon
    app.kubernetes.io/part-of: ibpt
spec:
  replicas: 1
  serviceName: ibpt-daemon
  selector:
    matchLabels:
      app.kubernetes.io/name: ibpt-daemon
  template:
    metadata:
      labels:
        app.kubernetes.io/name: ibpt-daemon
        app.kubernetes.io/part-of: ibpt
    spec:
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        fsGroupChangePolicy: OnRootMismatch
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: daemon
          image: ibpt:latest
          imagePullPolicy: IfNotPresent
          # args, not command: the image's entrypoint (tini) stays PID 1.
          args: ["ibpt-daemon", "--http", "0.0.0.0:7070", "--workers", "0.0.0.0:7071",
                 "--data", "/var/lib/ibpt"]
          ports:
            - name: http
              containerPort: 7070
              protocol: TCP
            - name: workers
              containerPort: 7071
              protocol: TCP
          readinessProbe:
            httpGet:
              path: /healthz
              port: http
            initialDelaySeconds: 2
            periodSeconds: 5
            timeoutSeconds: 2
            failureThreshold: 3
          livenessProbe:
            httpGet:
              path: /healthz
              port: http
            initialDelaySeconds: 10
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 6
          resources:
            requests:
              cpu: 250m
              memory: 256Mi
            limits:
              cpu: "2"
              memory: 2Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            runAsNonRoot: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: data
              mountPath: /var/lib/ibpt
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: tmp
          emptyDir:
            sizeLimit: 1Gi
  volumeClaimTemplates:
    - metadata:
        name: data
        labels:
          app.kubernetes.io/name: ibpt-daemon
          app.kubernetes.io/part-of: ibpt
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 10Gi
