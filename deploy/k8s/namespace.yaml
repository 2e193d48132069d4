# The namespace for the farm. Pod Security "restricted" is enforced: every
# pod here runs as non-root, without privilege escalation or capabilities,
# under the runtime's default seccomp profile. GPU access goes through the
# device plugin (resources.limits nvidia.com/gpu), which needs none of that.
apiVersion: v1
kind: Namespace
metadata:
  name: ibpt
  labels:
    app.kubernetes.io/part-of: ibpt
    pod-security.kubernetes.io/enforce: restricted
    pod-security.kubernetes.io/enforce-version: latest
    pod-security.kubernetes.io/warn: restricted
