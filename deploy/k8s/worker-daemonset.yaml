# One worker per NVIDIA GPU node, each with one GPU from the NVIDIA device
# plugin (or the GPU Operator, which also sets the node label used below).
# The worker connects to the daemon's Service; on deletion it gets SIGTERM
# and up to 60 s to hand its work back. For nodes with several GPUs raise
# nvidia.com/gpu to their count (the worker opens every device it is given).
# Image: ibpt:latest is a placeholder, as in daemon.yaml.
# The worker token comes from the Secret ibpt-worker-token (required: without
# it the pod does not start, visibly, rather than looping on refusals):
#   kubectl -n ibpt create secret generic ibpt-worker-token --from-file=token=worker.token
# mounted as a file readable by the worker's group only. A worker refused for
# its token exits 3 with the reason (kubectl logs), so the pod crash-loops
# visibly. /healthz (ready once the daemon welcomed it) and /metrics listen on
# the pod's port 9171 for the kubelet and Prometheus (not on the host).
apiVersion: apps/v1
kind: DaemonSet
metadata:
  name: ibpt-worker
  namespace: ibpt
  labels:
    app.kubernetes.io/name: ibpt-worker
    app.kubernetes.io/part-of: ibpt
spec:
  selector:
    matchLabels:
      app.kubernetes.io/name: ibpt-worker
  updateStrategy:
    type: RollingUpdate
    rollingUpdate:
      maxUnavailable: 1
  template:
    metadata:
      labels:
        app.kubernetes.io/name: ibpt-worker
        app.kubernetes.io/part-of: ibpt
    spec:
      terminationGracePeriodSeconds: 60
      nodeSelector:
        nvidia.com/gpu.present: "true"
      tolerations:
        - key: nvidia.com/gpu
          operator: Exists
          effect: NoSchedule
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001 # the token file's group
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: worker
          image: ibpt:latest
          imagePullPolicy: IfNotPresent
          # args, not command: the image's entrypoint (tini) stays PID 1.
          args: ["ibpt-worker", "--connect", "ibpt-daemon.ibpt.svc:7071", "--devices", "all",
                 "--name", "$(NODE_NAME)", "--token-file", "/run/secrets/ibpt/token",
                 "--tag", "gpu,nvidia", "--metrics", "0.0.0.0:9171", "--log-format", "json"]
          ports:
            - name: metrics
              containerPort: 9171
          readinessProbe:
            httpGet:
              path: /healthz
              port: metrics
            periodSeconds: 10
            failureThreshold: 3
          env:
            - name: NODE_NAME
              valueFrom:
                fieldRef:
                  fieldPath: spec.nodeName
            # Only the NVIDIA OpenCL driver (not PoCL's CPU device).
            - name: OCL_ICD_VENDORS
              value: /etc/OpenCL/vendors/nvidia.icd
            - name: NVIDIA_DRIVER_CAPABILITIES
              value: compute,utility
            - name: IBPT_CACHE_DIR
              value: /var/cache/ibpt/kernels
            - name: XDG_CACHE_HOME
              value: /var/cache/ibpt
            - name: CUDA_CACHE_PATH
              value: /var/cache/ibpt/nv
          resources:
            requests:
              cpu: "1"
              memory: 1Gi
            limits:
              memory: 8Gi
              nvidia.com/gpu: 1
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            runAsNonRoot: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: cache
              mountPath: /var/cache/ibpt
            - name: tmp
              mountPath: /tmp
            - name: token
              mountPath: /run/secrets/ibpt
              readOnly: true
      volumes:
        - name: token
          secret:
            secretName: ibpt-worker-token
            defaultMode: 0440
        - name: cache
          emptyDir:
            sizeLimit: 2Gi
        - name: tmp
          emptyDir:
            sizeLimit: 1Gi
