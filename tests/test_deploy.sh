#!/usr/bin/env bash
# Checks the deployment files under deploy/:
#  (a) the systemd units: `systemd-analyze verify` on copies whose ExecStart
#      points at stub executables (the real binaries need not be installed),
#      `systemd-analyze security --offline` exposure, the hardening the
#      units promise; self-tests that broken copies are rejected;
#  (b) the Kubernetes manifests against the Kubernetes 1.28 schemas
#      (kubernetes-validate --strict, from PyPI into BUILD/deploy-venv), plus
#      how they fit together; self-tests that broken manifests are rejected;
#  (c) the container image build, when a working container engine is here
#      (podman, buildah or docker); otherwise it says SKIPPED and does not
#      count the build as passed;
#  (d) a lint of deploy/container/Containerfile: stages, runtime packages,
#      and that the binaries it promises are the ones CMake installs.
# Usage: test_deploy.sh SOURCE_DIR BUILD_DIR
# Environment: IBPT_CONTAINER_BUILD_ARGS: extra arguments for the image build
# (e.g. "--build-arg CMAKE_BUILD_TYPE=RelWithDebInfo"). Where the engine's
# defaults cannot start containers (a sandbox without the rights crun needs),
# point CONTAINERS_CONF at a containers.conf that fixes them
# (deploy/container/README.md).
set -uo pipefail
SRC=$(cd "${1:?usage: test_deploy.sh SOURCE_DIR BUILD_DIR}" && pwd)
BUILD=$(mkdir -p "${2:?usage: test_deploy.sh SOURCE_DIR BUILD_DIR}" && cd "$2" && pwd)
DEPLOY=$SRC/deploy
K8S_VERSION=1.28.0

passed=0
failed=0
skipped=()
ok()   { echo "PASS: $*"; passed=$((passed + 1)); }
bad()  { echo "FAIL: $*"; failed=$((failed + 1)); }
skip() { echo "SKIPPED: $*"; skipped+=("$*"); }
check() { # check DESCRIPTION COMMAND...: passes when the command succeeds
  local what=$1; shift
  if "$@"; then ok "$what"; else bad "$what"; fi
}

WORK=$(mktemp -d "$BUILD/test_deploy.XXXXXX")
trap 'rm -rf "$WORK"' EXIT

# The binaries CMake installs: install(TARGETS name ...) in any CMakeLists.txt
# of the source tree (build trees and tests aside).
installed_targets() {
  find "$SRC" -name CMakeLists.txt -not -path "$SRC/build*" -not -path "$SRC/.git/*" -print0 |
    xargs -0 cat |
    tr '\n' ' ' | grep -oE 'install\(\s*TARGETS\s+[^)]*\)' |
    sed -E 's/install\(\s*TARGETS\s+//; s/\)//; s/\b(RUNTIME|LIBRARY|ARCHIVE|DESTINATION|COMPONENT)\b.*//' |
    tr ' ' '\n' | grep -v '^$' | sort -u
}
INSTALLED=$(installed_targets)
echo "CMake installs: $(echo $INSTALLED)"
# The farm's sources are in the tree once both of these exist; until then a
# promised binary that nothing installs is a note, not a failure.
farm_present() { [ -f "$SRC/daemon/CMakeLists.txt" ] && [ -f "$SRC/client/CMakeLists.txt" ]; }

###########################################################################
echo "== (a) systemd units"
UNITS=(ibpt-daemon ibpt-worker)

# verify_unit FILE: 0 when systemd-analyze verify accepts FILE without a word
# about it. verify exits 0 on unknown keys and unparsable values (it only
# logs "ignoring"), so any message naming the unit counts as a rejection.
verify_unit() {
  local file=$1 name out rc
  name=$(basename "$file")
  out=$(systemd-analyze verify --man=no "$file" 2>&1); rc=$?
  local about
  about=$(grep -F "$name" <<<"$out" || true)
  if [ -n "$out" ] && [ -z "$about" ]; then
    echo "  (systemd-analyze, not about $name): $out"
  fi
  if [ $rc -ne 0 ] || [ -n "$about" ]; then
    [ -n "$out" ] && sed 's/^/  verify: /' <<<"$out"
    return 1
  fi
  return 0
}
rejected() { ! verify_unit "$1" >/dev/null 2>&1; }
# exposure_ok FILE: systemd-analyze security rates FILE at most 3.0 ("OK").
exposure_ok() {
  systemd-analyze security --offline=yes --threshold=30 --no-pager "$1" >/dev/null 2>&1
}

if ! command -v systemd-analyze >/dev/null; then
  bad "systemd-analyze not found (Debian package systemd): cannot verify the units"
else
  mkdir -p "$WORK/bin" "$WORK/units" "$WORK/broken"
  for u in "${UNITS[@]}"; do
    f=$DEPLOY/systemd/$u.service
    if [ ! -f "$f" ]; then bad "$f missing"; continue; fi
    check "$u.service: ExecStart runs /usr/local/bin/$u" \
      grep -qE "^ExecStart=/usr/local/bin/$u( |$)" "$f"
    # Stub executables of the same names, and copies of the units whose
    # ExecStart points at them: verify then checks everything else.
    printf '#!/bin/sh\nexit 0\n' > "$WORK/bin/$u"; chmod +x "$WORK/bin/$u"
    sed "s#/usr/local/bin/#$WORK/bin/#g" "$f" > "$WORK/units/$u.service"
    check "$u.service: systemd-analyze verify accepts it" verify_unit "$WORK/units/$u.service"
    check "$u.service: offline security exposure at most 3.0" exposure_ok "$WORK/units/$u.service"
  done

  # Self-tests: copies broken on purpose must be rejected.
  W=$WORK/units/ibpt-worker.service
  D=$WORK/units/ibpt-daemon.service
  sed 's/^\[Service\]/[Service]\nProtectSystm=strict/' "$D" > "$WORK/broken/unknown-key.service"
  sed 's/^Restart=on-failure/Restart=sometimes/' "$D" > "$WORK/broken/bad-restart.service"
  sed 's/^TimeoutStopSec=.*/TimeoutStopSec=sixty/' "$W" > "$WORK/broken/bad-time.service"
  sed 's/^\[Service\]/[Servce]/' "$W" > "$WORK/broken/unknown-section.service"
  sed "s#$WORK/bin/ibpt-worker#$WORK/bin/no-such-binary#" "$W" > "$WORK/broken/missing-binary.service"
  for b in unknown-key bad-restart bad-time unknown-section missing-binary; do
    check "self-test: verify rejects a unit with $b" rejected "$WORK/broken/$b.service"
  done
  printf '[Service]\nExecStart=%s\n' "$WORK/bin/ibpt-worker" > "$WORK/broken/unhardened.service"
  check "self-test: the exposure threshold rejects an unhardened unit" \
    bash -c "! systemd-analyze security --offline=yes --threshold=30 --no-pager \"\$1\" >/dev/null 2>&1" _ "$WORK/broken/unhardened.service"

  # What the units promise, setting by setting.
  has() { grep -qE "^$2" "$DEPLOY/systemd/$1.service"; }
  hasnt() { ! grep -qE "^$2" "$DEPLOY/systemd/$1.service"; }
  for u in "${UNITS[@]}"; do
    [ -f "$DEPLOY/systemd/$u.service" ] || continue
    for s in 'ProtectSystem=strict$' 'ProtectHome=(yes|true)$' 'NoNewPrivileges=(yes|true)$' \
             'PrivateTmp=(yes|true)$' 'Restart=on-failure$' 'RestartSec=' 'KillSignal=SIGTERM$' \
             '(DynamicUser=(yes|true)|User=ibpt)$'; do
      label=${s%%=*}; label=${label#\(}
      check "$u.service sets $label" has "$u" "$s"
    done
  done
  if [ -f "$DEPLOY/systemd/ibpt-daemon.service" ]; then
    check "ibpt-daemon.service: StateDirectory=ibpt, --data in it" \
      bash -c "grep -qE '^StateDirectory=ibpt$' '$DEPLOY/systemd/ibpt-daemon.service' &&
               grep -qE '^ExecStart=.*--data (%S/ibpt|/var/lib/ibpt)' '$DEPLOY/systemd/ibpt-daemon.service'"
  fi
  if [ -f "$DEPLOY/systemd/ibpt-worker.service" ]; then
    wk() { grep -E "^$1=" "$DEPLOY/systemd/ibpt-worker.service" | tail -n 1 | cut -d= -f2-; }
    t=$(wk TimeoutStopSec)
    secs=$(sed -E 's/^([0-9]+)(s|sec)?$/\1/; s/^([0-9]+)min$/\1*60/' <<<"$t")
    check "ibpt-worker.service: TimeoutStopSec ($t) at least 60 s" \
      bash -c "[[ '$secs' =~ ^[0-9*]+$ ]] && [ \$(( $secs )) -ge 60 ]"
    check "ibpt-worker.service: no PrivateDevices (GPUs)" hasnt ibpt-worker 'PrivateDevices=(yes|true)'
    check "ibpt-worker.service: no MemoryDenyWriteExecute (OpenCL JIT)" \
      hasnt ibpt-worker 'MemoryDenyWriteExecute=(yes|true)'
    check "ibpt-worker.service: DeviceAllow for DRM, KFD and NVIDIA nodes" \
      bash -c "for d in char-drm char-kfd 'char-nvidia'; do grep -qE \"^DeviceAllow=\$d\" '$DEPLOY/systemd/ibpt-worker.service' || exit 1; done"
    check "ibpt-worker.service: SupplementaryGroups video and render" \
      bash -c "grep -E '^SupplementaryGroups=' '$DEPLOY/systemd/ibpt-worker.service' | grep -qw video &&
               grep -E '^SupplementaryGroups=' '$DEPLOY/systemd/ibpt-worker.service' | grep -qw render"
    # Every ${VAR} that ExecStart uses has a default in the unit and the
    # example EnvironmentFile sets only NAME=value lines.
    vars=$(grep -E '^ExecStart=' "$DEPLOY/systemd/ibpt-worker.service" | grep -oE '\$\{?[A-Z_][A-Z0-9_]*' | tr -d '${' | sort -u)
    missing=""
    for v in $vars; do grep -qE "^Environment=$v=" "$DEPLOY/systemd/ibpt-worker.service" || missing+=" $v"; done
    check "ibpt-worker.service: ExecStart's variables have defaults ($(echo $vars))" test -z "$missing"
    envf=$DEPLOY/systemd/ibpt-worker.env
    check "ibpt-worker.env: sets IBPT_DAEMON_ADDR, only NAME=value and comments" \
      bash -c "[ -f '$envf' ] && grep -qE '^IBPT_DAEMON_ADDR=[^ ]+:[0-9]+$' '$envf' &&
               ! grep -vE '^(#.*|[A-Za-z_][A-Za-z0-9_]*=.*|[[:space:]]*)$' '$envf'"
    check "ibpt-worker.service reads the EnvironmentFile /etc/ibpt/worker.env" \
      has ibpt-worker 'EnvironmentFile=-?/etc/ibpt/worker.env$'
  fi
fi

###########################################################################
echo "== (b) Kubernetes manifests (schemas of $K8S_VERSION)"
VENV=$BUILD/deploy-venv
KV=$VENV/bin/kubernetes-validate
if [ ! -x "$KV" ]; then
  echo "installing kubernetes-validate from PyPI into $VENV"
  rm -rf "$VENV"
  if ! python3 -m venv "$VENV" > "$WORK/venv.log" 2>&1; then
    cat "$WORK/venv.log"
    bad "python3 -m venv failed (Debian: apt-get install python3-venv)"
  elif ! timeout 600 "$VENV/bin/pip" install --quiet --retries 2 --timeout 60 kubernetes-validate > "$WORK/pip.log" 2>&1; then
    tail -n 20 "$WORK/pip.log"
    bad "could not install kubernetes-validate from PyPI into $VENV (is PyPI reachable?): the manifests are NOT validated"
    rm -rf "$VENV"
  fi
fi
MANIFESTS=()
for f in "$DEPLOY"/k8s/*.yaml "$DEPLOY"/k8s/*.yml; do [ -f "$f" ] && MANIFESTS+=("$f"); done
for f in namespace.yaml daemon.yaml daemon-service.yaml worker-daemonset.yaml; do
  check "deploy/k8s/$f exists" test -f "$DEPLOY/k8s/$f"
done

# k8s_valid FILE: 0 when every document of FILE passes the strict schema of
# $K8S_VERSION. kubernetes-validate exits 0 on a kind it has no schema for
# (a warning only), so every document must be reported as passed.
k8s_valid() {
  local file=$1 out rc docs npass
  out=$("$KV" -k "$K8S_VERSION" --strict "$file" 2>&1); rc=$?
  docs=$("$VENV/bin/python" -c 'import sys, yaml; print(sum(1 for d in yaml.safe_load_all(open(sys.argv[1])) if d is not None))' "$file" 2>/dev/null || echo 0)
  npass=$(grep -c "passed for resource" <<<"$out")
  if [ $rc -ne 0 ] || [ "$docs" -eq 0 ] || [ "$npass" -ne "$docs" ] || grep -qE '^(WARN|ERROR)' <<<"$out"; then
    sed 's/^/  kubernetes-validate: /' <<<"$out"
    return 1
  fi
  return 0
}
k8s_rejected() { ! k8s_valid "$1" >/dev/null 2>&1; }

if [ -x "$KV" ]; then
  for f in "${MANIFESTS[@]}"; do
    check "k8s/$(basename "$f"): valid against Kubernetes $K8S_VERSION (--strict)" k8s_valid "$f"
  done
  # Self-tests.
  B=$WORK/k8s-broken; mkdir -p "$B"
  cat > "$B/replicas-string.yaml" <<'EOF'
apiVersion: apps/v1
kind: Deployment
metadata: {name: broken, namespace: ibpt}
spec:
  replicas: "one"
  selector: {matchLabels: {app: broken}}
  template:
    metadata: {labels: {app: broken}}
    spec:
      containers: [{name: c, image: ibpt:latest}]
EOF
  sed 's/replicas: "one"/replicas: 1/; s/containers:/containerz:/' "$B/replicas-string.yaml" > "$B/unknown-field.yaml"
  sed 's/replicas: "one"/replicas: 1/; s/kind: Deployment/kind: Deploymnt/' "$B/replicas-string.yaml" > "$B/unknown-kind.yaml"
  printf 'apiVersion: v1\nkind: Service\nmetadata: {name: x\n' > "$B/bad-yaml.yaml"
  sed 's/replicas: "one"/replicas: 1/' "$B/replicas-string.yaml" > "$B/good.yaml"
  check "self-test: the schema check accepts a correct Deployment" k8s_valid "$B/good.yaml"
  for b in replicas-string unknown-field unknown-kind bad-yaml; do
    check "self-test: the schema check rejects a manifest with $b" k8s_rejected "$B/$b.yaml"
  done

  # How the manifests fit together.
  cat > "$WORK/k8s_check.py" <<'EOF'
import sys, yaml, glob, os
d = sys.argv[1]
docs = []
for f in sorted(glob.glob(os.path.join(d, "*.yaml")) + glob.glob(os.path.join(d, "*.yml"))):
    for doc in yaml.safe_load_all(open(f)):
        if doc:
            docs.append((os.path.basename(f), doc))
fails = 0
def check(what, cond):
    global fails
    print(("PASS: " if cond else "FAIL: ") + "k8s: " + what)
    fails += 0 if cond else 1
def find(kind, name):
    for f, x in docs:
        if x.get("kind") == kind and x["metadata"].get("name") == name:
            return x
    return None
def pod(x): return x["spec"]["template"]["spec"]
def containers(x): return pod(x)["containers"]
def cmdline(c): return " ".join(c.get("command", []) + c.get("args", []))
def nonroot(x):
    p = pod(x).get("securityContext", {})
    return all(p.get("runAsNonRoot") or c.get("securityContext", {}).get("runAsNonRoot") for c in containers(x)) \
        and all(c.get("securityContext", {}).get("allowPrivilegeEscalation") is False for c in containers(x))

ns = find("Namespace", "ibpt")
check("Namespace ibpt", ns is not None)
check("every namespaced object is in namespace ibpt",
      all(x["metadata"].get("namespace") == "ibpt" for f, x in docs if x["kind"] != "Namespace"))
daemon = find("StatefulSet", "ibpt-daemon") or find("Deployment", "ibpt-daemon")
check("daemon: a StatefulSet or Deployment ibpt-daemon", daemon is not None)
if daemon:
    c = containers(daemon)[0]
    check("daemon: 1 replica", daemon["spec"].get("replicas") == 1)
    check("daemon: runs ibpt-daemon on 0.0.0.0:7070/7071 with --data /var/lib/ibpt",
          all(s in cmdline(c) for s in ("ibpt-daemon", "--http 0.0.0.0:7070", "--workers 0.0.0.0:7071", "--data /var/lib/ibpt")))
    for p in ("readinessProbe", "livenessProbe"):
        check("daemon: %s GET /healthz" % p, c.get(p, {}).get("httpGet", {}).get("path") == "/healthz")
    r = c.get("resources", {})
    check("daemon: resource requests and limits (cpu, memory)",
          all(k in r.get("requests", {}) and k in r.get("limits", {}) for k in ("cpu", "memory")))
    check("daemon: non-root, no privilege escalation", nonroot(daemon))
    mount = [m for m in c.get("volumeMounts", []) if m["mountPath"] == "/var/lib/ibpt"]
    claims = [t["metadata"]["name"] for t in daemon["spec"].get("volumeClaimTemplates", [])]
    claims += [v["name"] for v in pod(daemon).get("volumes", []) if "persistentVolumeClaim" in v]
    check("daemon: /var/lib/ibpt on a PersistentVolumeClaim", bool(mount) and mount[0]["name"] in claims)
    labels = daemon["spec"]["template"]["metadata"]["labels"]
    ports = {p["name"]: p["containerPort"] for p in c.get("ports", [])}
svc = find("Service", "ibpt-daemon")
check("Service ibpt-daemon", svc is not None)
if svc and daemon:
    sp = {p["name"]: p for p in svc["spec"]["ports"]}
    check("service: ClusterIP", svc["spec"].get("type", "ClusterIP") == "ClusterIP")
    check("service: ports http 7070 and workers 7071",
          sp.get("http", {}).get("port") == 7070 and sp.get("workers", {}).get("port") == 7071)
    check("service: selects the daemon's pods",
          all(labels.get(k) == v for k, v in svc["spec"]["selector"].items()))
    check("service: target ports are the daemon container's",
          all(ports.get(p.get("targetPort")) == p["port"] or p.get("targetPort") == p["port"] for p in sp.values()))
w = find("DaemonSet", "ibpt-worker")
check("DaemonSet ibpt-worker", w is not None)
if w:
    c = containers(w)[0]
    ps = pod(w)
    check("worker: runs ibpt-worker --connect ibpt-daemon.ibpt.svc:7071",
          "ibpt-worker" in cmdline(c) and "--connect ibpt-daemon.ibpt.svc:7071" in cmdline(c))
    check("worker: limits nvidia.com/gpu", "nvidia.com/gpu" in c.get("resources", {}).get("limits", {}))
    check("worker: tolerates nvidia.com/gpu", any(t.get("key") == "nvidia.com/gpu" for t in ps.get("tolerations", [])))
    check("worker: nodeSelector for GPU nodes", any("nvidia.com/gpu" in k for k in ps.get("nodeSelector", {})))
    check("worker: terminationGracePeriodSeconds >= 60", ps.get("terminationGracePeriodSeconds", 30) >= 60)
    check("worker: non-root, no privilege escalation", nonroot(w))
imgs = {c["image"] for f, x in docs if x["kind"] in ("StatefulSet", "Deployment", "DaemonSet") for c in containers(x)}
check("images: ibpt:latest (%s)" % ", ".join(sorted(imgs)), imgs == {"ibpt:latest"})
sys.exit(1 if fails else 0)
EOF
  out=$("$VENV/bin/python" "$WORK/k8s_check.py" "$DEPLOY/k8s" 2>&1)
  echo "$out"
  passed=$((passed + $(grep -c '^PASS: ' <<<"$out")))
  failed=$((failed + $(grep -c '^FAIL: ' <<<"$out")))
  grep -qE '^(PASS|FAIL): ' <<<"$out" || bad "k8s consistency check did not run: $out"
fi

###########################################################################
echo "== (d) Containerfile lint"
CF=$DEPLOY/container/Containerfile
if [ ! -f "$CF" ]; then
  bad "deploy/container/Containerfile missing"
else
  # The file with continuation lines joined, comments dropped.
  flat=$(sed -E '/^\s*#/d' "$CF" | sed -e ':a' -e '/\\$/N; s/\\\n//; ta')
  froms=$(grep -ciE '^FROM ' <<<"$flat")
  check "Containerfile: two stages (FROM lines: $froms)" test "$froms" -ge 2
  check "Containerfile: every FROM is Debian 12 (debian:bookworm)" \
    bash -c "! grep -iE '^FROM ' <<<\"\$1\" | grep -vqE '^FROM ([a-z0-9.]+/)*(library/)?debian:bookworm( |$)'" _ "$flat"
  check "Containerfile: the first stage is named (FROM ... AS build)" \
    bash -c "grep -iE '^FROM ' <<<\"\$1\" | head -n 1 | grep -qiE ' AS build$'" _ "$flat"
  build_stage=$(awk 'BEGIN{IGNORECASE=1} /^FROM /{n++} n==1' <<<"$flat")
  run_stage=$(awk 'BEGIN{IGNORECASE=1} /^FROM /{n++} n>=2' <<<"$flat" | awk 'BEGIN{IGNORECASE=1} /^FROM /{s=""} {s=s $0 "\n"} END{printf "%s", s}')
  check "Containerfile: the build stage runs deploy/install-deps.sh" grep -q 'deploy/install-deps.sh' <<<"$build_stage"
  check "Containerfile: the build stage configures, builds and installs into /opt/ibpt" \
    bash -c "grep -q 'CMAKE_INSTALL_PREFIX=/opt/ibpt' <<<\"\$1\" && grep -q 'cmake --build' <<<\"\$1\" && grep -q 'cmake --install' <<<\"\$1\"" _ "$build_stage"
  check "Containerfile: the runtime stage copies /opt/ibpt from the build stage" \
    grep -qE '^COPY --from=build /opt/ibpt /opt/ibpt' <<<"$run_stage"
  missing=""
  for p in ocl-icd-libopencl1 libuv1 libh2o0.13 libopenexr-3-1-30 libcjson1 libassimp5 libpng16-16 \
           libzstd1 libssl3 libcurl4 libarchive13 curl; do
    grep -qE "(^|[[:space:]])$p([[:space:]]|$)" <<<"$run_stage" || missing+=" $p"
  done
  check "Containerfile: the runtime stage installs the runtime packages${missing:+ (missing:$missing)}" test -z "$missing"
  devs=$(grep -oE '[a-z0-9.+-]+-dev\b' <<<"$run_stage" | sort -u | tr '\n' ' ')
  check "Containerfile: no -dev packages at run time${devs:+ ($devs)}" test -z "$devs"
  user=$(grep -E '^USER ' <<<"$run_stage" | tail -n 1 | awk '{print $2}')
  check "Containerfile: runs as a non-root USER (${user:-none})" \
    bash -c "[ -n '$user' ] && ! [[ '$user' =~ ^(0|root)(:|$) ]]"
  check "Containerfile: EXPOSE 7070 and 7071" \
    bash -c "grep -E '^EXPOSE ' <<<\"\$1\" | grep -q 7070 && grep -E '^EXPOSE ' <<<\"\$1\" | grep -q 7071" _ "$run_stage"
  check "Containerfile: HEALTHCHECK with curl on /healthz" \
    bash -c "grep -E '^HEALTHCHECK ' <<<\"\$1\" | grep -q 'curl' && grep -E '^HEALTHCHECK ' <<<\"\$1\" | grep -q '/healthz'" _ "$run_stage"
  cmd=$(grep -E '^CMD ' <<<"$run_stage" | tail -n 1 | tr -d '[],"')
  check "Containerfile: CMD is the daemon on 0.0.0.0:7070/7071, data /var/lib/ibpt" \
    bash -c "for s in ibpt-daemon '--http 0.0.0.0:7070' '--workers 0.0.0.0:7071' '--data /var/lib/ibpt'; do grep -qF -- \"\$s\" <<<'$cmd' || exit 1; done"
  # The binaries the image promises against what CMake installs.
  promised=$(grep -E '^ARG IBPT_BINARIES=' <<<"$build_stage" | head -n 1 | cut -d= -f2- | tr -d '"')
  check "Containerfile: names the binaries it promises (ARG IBPT_BINARIES: $promised)" test -n "$promised"
  not_promised=""
  for t in $INSTALLED; do grep -qw -- "$t" <<<"$promised" || not_promised+=" $t"; done
  check "Containerfile: promises every binary CMake installs${not_promised:+ (not:$not_promised)}" test -z "$not_promised"
  not_installed=""
  for b in $promised ibpt-daemon ibpt-worker; do grep -qx -- "$b" <<<"$INSTALLED" || not_installed+=" $b"; done
  not_installed=$(tr ' ' '\n' <<<"$not_installed" | sort -u | tr '\n' ' ' | sed 's/^ *//; s/ *$//')
  if [ -z "$not_installed" ]; then
    ok "Containerfile, units and manifests run only binaries CMake installs ($(echo $INSTALLED))"
  elif farm_present; then
    bad "binaries used by deploy/ that no CMakeLists.txt installs: $not_installed"
  else
    echo "NOTE: not installed by CMake yet (daemon/ or client/ not in the tree): $not_installed"
  fi
fi

###########################################################################
echo "== documentation"
for f in README.md container/README.md k8s/README.md; do
  check "deploy/$f exists" test -s "$DEPLOY/$f"
done
if [ -f "$DEPLOY/README.md" ]; then
  for s in "$DEPLOY"/*.sh; do
    n=$(basename "$s")
    check "deploy/README.md mentions $n" grep -q "$n" "$DEPLOY/README.md"
  done
fi

###########################################################################
echo "== (c) container image build"
ENGINE=""
why=""
for e in podman buildah docker; do
  if ! command -v "$e" >/dev/null; then why+="$e not installed; "; continue; fi
  if [ "$e" = buildah ]; then info=(buildah info); else info=("$e" info); fi
  if timeout 60 "${info[@]}" >/dev/null 2>&1; then ENGINE=$e; break; fi
  why+="$e info failed; "
done
BASE=docker.io/library/debian:bookworm
IMAGE=localhost/ibpt:test-deploy
read -r -a XARGS <<<"${IBPT_CONTAINER_BUILD_ARGS:-}"
if [ -z "$ENGINE" ]; then
  skip "no container engine (podman info failed: ${why%; }): the image was NOT built"
else
  echo "container engine: $ENGINE"
  have_base() {
    case $ENGINE in
      podman) podman image exists "$BASE" ;;
      buildah) buildah inspect --type image "$BASE" >/dev/null 2>&1 ;;
      docker) docker image inspect "$BASE" >/dev/null 2>&1 ;;
    esac
  }
  if ! have_base && ! timeout 180 "$ENGINE" pull "$BASE" > "$WORK/pull.log" 2>&1; then
    tail -n 3 "$WORK/pull.log"
    skip "container build: base image $BASE is not here and cannot be pulled: the image was NOT built"
  else
    # Can this engine run a container at all here? (Sandboxes without the
    # cgroup or rlimit rights a runtime needs cannot; that is the machine,
    # not the Containerfile.)
    if [ "$ENGINE" = buildah ]; then
      probe=(bash -c "c=\$(buildah from $BASE) && buildah run \$c true; r=\$?; buildah rm \$c >/dev/null 2>&1; exit \$r")
    else
      probe=("$ENGINE" run --rm --network none "$BASE" true)
    fi
    if ! timeout 120 "${probe[@]}" > "$WORK/probe.log" 2>&1; then
      tail -n 3 "$WORK/probe.log"
      skip "container build: $ENGINE cannot run a container on this machine (see CONTAINERS_CONF in deploy/container/README.md): the image was NOT built"
    else
      printf 'build\nbuild-*\nout\n.git\n' > "$WORK/containerignore"
      bargs=(-f "$CF" -t "$IMAGE")
      case $ENGINE in
        podman|buildah) bargs+=(--format docker --ignorefile "$WORK/containerignore") ;;
      esac
      if [ "$ENGINE" = buildah ]; then bcmd=(buildah bud); else bcmd=("$ENGINE" build); fi
      echo "building: ${bcmd[*]} ${XARGS[*]} ${bargs[*]} $SRC"
      if timeout 780 "${bcmd[@]}" "${XARGS[@]}" "${bargs[@]}" "$SRC" > "$WORK/build.log" 2>&1; then
        ok "container image builds ($ENGINE)"
        if [ "$ENGINE" != buildah ]; then
          smoke='for b in ibpt-daemon ibpt-worker ibpt ibpt-render; do command -v $b >/dev/null || { echo "missing $b"; exit 1; }; done
                 ibpt-daemon --http 127.0.0.1:17970 --workers 127.0.0.1:17971 --data /var/lib/ibpt & p=$!
                 r=1; for i in $(seq 1 50); do if curl -fsS http://127.0.0.1:17970/healthz; then r=0; break; fi; sleep 0.2; done
                 kill -TERM $p; wait $p || { echo "ibpt-daemon exited $? on SIGTERM"; exit 1; }; exit $r'
          check "container image: binaries on PATH; the daemon answers /healthz and exits cleanly on SIGTERM" \
            timeout 120 "$ENGINE" run --rm --network none "$IMAGE" sh -c "$smoke"
        fi
      else
        tail -n 30 "$WORK/build.log"
        bad "container image build failed ($ENGINE)"
      fi
    fi
  fi
fi

###########################################################################
if [ ${#skipped[@]} -gt 0 ]; then
  echo "skipped (not counted as passed):"
  for s in "${skipped[@]}"; do echo "  SKIPPED: $s"; done
fi
echo "test_deploy: $passed checks passed, $failed failed"
[ "$failed" -eq 0 ]
