#!/usr/bin/env python3
"""Asserts the hardening properties of deploy/ (run by deploy/check-manifests.sh, which
first validates deploy/k8s/*.yaml against the Kubernetes schemas).

    check-hardening.py REPO_ROOT

Checks the Kubernetes manifests, docker-compose.yml and the Dockerfile for the
properties a regression could silently drop: non-root numeric user matching the image,
read-only root filesystem, no privilege escalation, all capabilities dropped, seccomp,
resource requests and limits, gRPC probes on the coordinator's health port, Secrets
mounted read-only and not world-readable, pinned image tags (never :latest), no
--insecure, NetworkPolicies, the backup CronJob, compose ports on 127.0.0.1 only.
Prints one line per check; exits 1 if any fails. Needs PyYAML.
"""

import re
import sys
import tomllib
from pathlib import Path

import yaml

NAMESPACE = "i2s-sweep"
PART_OF = ("app.kubernetes.io/part-of", "i2s-sweep")
ROLE = "i2s-sweep/role"
API_PORT = 7070
HEALTH_PORT = 7071

passed = 0
failed = []


def check(ok, what, detail=""):
    global passed
    if ok:
        passed += 1
        print(f"  ok    {what}")
    else:
        failed.append(f"{what}: {detail}" if detail else what)
        print(f"  FAIL  {what}" + (f": {detail}" if detail else ""))


def section(title):
    print(f"\n{title}")


def image_problem(image, expected):
    """None if `image` is the pinned `expected` image, else why not."""
    if not isinstance(image, str) or not image:
        return "no image"
    name, _, tag = image.rpartition(":") if ":" in image.split("/")[-1] else (image, "", "")
    if not tag:
        return f"{image}: no tag (means :latest)"
    if tag == "latest":
        return f"{image}: :latest is not a pinned tag"
    if image != expected:
        return f"{image}: expected {expected} (the workspace version in Cargo.toml)"
    return None


def pod_templates(doc):
    """(label, pod template) pairs of a workload document."""
    kind = doc.get("kind")
    spec = doc.get("spec") or {}
    if kind in ("Deployment", "StatefulSet", "DaemonSet", "ReplicaSet", "Job"):
        return [spec.get("template") or {}]
    if kind == "CronJob":
        return [((spec.get("jobTemplate") or {}).get("spec") or {}).get("template") or {}]
    if kind == "Pod":
        return [doc]
    return []


def words(container):
    return [str(x) for x in (container.get("command") or []) + (container.get("args") or [])]


def check_pod(where, tmpl, uid, expected_image):
    meta = tmpl.get("metadata") or {}
    labels = meta.get("labels") or {}
    spec = tmpl.get("spec") or {}
    check(labels.get(PART_OF[0]) == PART_OF[1],
          f"{where}: pod labelled {PART_OF[0]}={PART_OF[1]} (default-deny NetworkPolicy applies)")
    check(ROLE in labels, f"{where}: pod has a {ROLE} label")
    check(spec.get("automountServiceAccountToken") is False,
          f"{where}: automountServiceAccountToken: false")
    for k in ("hostNetwork", "hostPID", "hostIPC"):
        check(not spec.get(k), f"{where}: no {k}")
    psc = spec.get("securityContext") or {}
    check(psc.get("runAsNonRoot") is True, f"{where}: pod runAsNonRoot: true")
    check(psc.get("runAsUser") == uid and psc.get("runAsGroup") == uid,
          f"{where}: pod runAsUser/runAsGroup = {uid} (the image's user)",
          f"got {psc.get('runAsUser')}/{psc.get('runAsGroup')}")
    check(psc.get("fsGroup") == uid, f"{where}: pod fsGroup = {uid} (Secrets/volumes readable)",
          f"got {psc.get('fsGroup')}")
    check((psc.get("seccompProfile") or {}).get("type") == "RuntimeDefault",
          f"{where}: pod seccompProfile RuntimeDefault")

    volumes = {v.get("name"): v for v in spec.get("volumes") or []}
    for name, v in volumes.items():
        check("hostPath" not in v, f"{where}: volume {name} is not a hostPath")
        if "secret" in v:
            mode = v["secret"].get("defaultMode")
            check(isinstance(mode, int) and mode & 0o137 == 0,
                  f"{where}: Secret volume {name} defaultMode has no write/other bits (<= 0440)",
                  f"got {oct(mode) if isinstance(mode, int) else mode}")
        if "emptyDir" in v:
            check(bool((v["emptyDir"] or {}).get("sizeLimit")),
                  f"{where}: emptyDir {name} has a sizeLimit")

    containers = (spec.get("initContainers") or []) + (spec.get("containers") or [])
    check(bool(containers), f"{where}: has containers")
    for c in containers:
        cw = f"{where}/{c.get('name')}"
        problem = image_problem(c.get("image"), expected_image)
        check(problem is None, f"{cw}: image pinned to {expected_image}", problem or "")
        check(c.get("imagePullPolicy") == "IfNotPresent", f"{cw}: imagePullPolicy IfNotPresent",
              f"got {c.get('imagePullPolicy')}")
        sc = c.get("securityContext") or {}
        check(sc.get("readOnlyRootFilesystem") is True, f"{cw}: readOnlyRootFilesystem: true")
        check(sc.get("allowPrivilegeEscalation") is False, f"{cw}: allowPrivilegeEscalation: false")
        check(not sc.get("privileged"), f"{cw}: not privileged")
        caps = sc.get("capabilities") or {}
        check("ALL" in (caps.get("drop") or []) and not caps.get("add"),
              f"{cw}: capabilities drop ALL, add none", f"got {caps}")
        check(sc.get("runAsNonRoot", psc.get("runAsNonRoot")) is True, f"{cw}: runAsNonRoot")
        eff_uid = sc.get("runAsUser", psc.get("runAsUser"))
        check(eff_uid == uid, f"{cw}: runs as uid {uid}", f"got {eff_uid}")
        sp = sc.get("seccompProfile", psc.get("seccompProfile")) or {}
        check(sp.get("type") == "RuntimeDefault", f"{cw}: seccompProfile RuntimeDefault")
        res = c.get("resources") or {}
        for kind in ("requests", "limits"):
            got = res.get(kind) or {}
            check("cpu" in got and "memory" in got, f"{cw}: resources.{kind} cpu and memory",
                  f"got {got}")
        mounts = {m.get("mountPath"): m for m in c.get("volumeMounts") or []}
        tmp = mounts.get("/tmp")
        check(tmp is not None and "emptyDir" in volumes.get(tmp.get("name"), {}),
              f"{cw}: /tmp is a writable emptyDir (root filesystem is read-only)")
        for m in mounts.values():
            if "secret" in volumes.get(m.get("name"), {}):
                check(m.get("readOnly") is True, f"{cw}: Secret {m.get('name')} mounted readOnly")
        check("--insecure" not in words(c), f"{cw}: no --insecure")
    return containers, volumes


def check_k8s(root, uid, expected_image):
    section("Kubernetes manifests (deploy/k8s/*.yaml)")
    docs = []
    for f in sorted((root / "deploy/k8s").glob("*.yaml")):
        for d in yaml.safe_load_all(f.read_text()):
            if d:
                docs.append((f.name, d))
    check(bool(docs), "deploy/k8s has manifests")
    by_kind = {}
    for fname, d in docs:
        by_kind.setdefault(d.get("kind"), []).append(d)
        name = f"{fname}: {d.get('kind')}/{(d.get('metadata') or {}).get('name')}"
        if d.get("kind") != "Namespace":
            check((d.get("metadata") or {}).get("namespace") == NAMESPACE,
                  f"{name}: namespace {NAMESPACE}")
        check(d.get("kind") != "Secret",
              f"{name}: is not a Secret (Secrets are created from files, never committed)")

    pods = {}
    for fname, d in docs:
        for tmpl in pod_templates(d):
            where = f"{d['kind']}/{d['metadata']['name']}"
            pods[where] = (d, tmpl, *check_pod(where, tmpl, uid, expected_image))

    # The coordinator.
    sts = [d for d in by_kind.get("StatefulSet", []) if d["metadata"]["name"] == "i2s-coordinator"]
    check(len(sts) == 1, "StatefulSet/i2s-coordinator exists")
    if sts:
        s = sts[0]
        where = "StatefulSet/i2s-coordinator"
        check(s["spec"].get("replicas") == 1, f"{where}: replicas: 1 (single SQLite writer)")
        check(bool(s["spec"].get("volumeClaimTemplates")), f"{where}: database on a PVC")
        _, tmpl, containers, volumes = pods[where]
        c = next((c for c in containers if c.get("name") == "coordinator"), {})
        w = words(c)
        for flag in ("--token-file", "--tls-cert", "--tls-key", "--client-ca", "--health-listen"):
            check(flag in w, f"{where}: serve {flag}")
        hl = w[w.index("--health-listen") + 1] if "--health-listen" in w[:-1] else ""
        check(hl.endswith(f":{HEALTH_PORT}"), f"{where}: --health-listen on port {HEALTH_PORT}",
              f"got {hl!r}")
        ls = w[w.index("--listen") + 1] if "--listen" in w[:-1] else ""
        check(ls.endswith(f":{API_PORT}"), f"{where}: --listen on port {API_PORT}", f"got {ls!r}")
        ports = {p.get("containerPort") for p in c.get("ports") or []}
        check({API_PORT, HEALTH_PORT} <= ports, f"{where}: declares ports {API_PORT} and {HEALTH_PORT}")
        for probe in ("readinessProbe", "livenessProbe", "startupProbe"):
            g = (c.get(probe) or {}).get("grpc") or {}
            check(g.get("port") == HEALTH_PORT, f"{where}: {probe} is a grpc probe on {HEALTH_PORT}",
                  f"got {c.get(probe)}")

    # The workers.
    dep = [d for d in by_kind.get("Deployment", []) if d["metadata"]["name"] == "i2s-worker"]
    check(len(dep) == 1, "Deployment/i2s-worker exists")
    if dep:
        where = "Deployment/i2s-worker"
        _, tmpl, containers, volumes = pods[where]
        c = containers[0]
        env = {e["name"]: e for e in c.get("env") or []}
        url = (env.get("I2S_COORDINATOR") or {}).get("value", "")
        check(url.startswith("https://"), f"{where}: I2S_COORDINATOR is https", f"got {url!r}")
        mounts = {m["mountPath"]: m for m in c.get("volumeMounts") or []}
        for var in ("I2S_TOKEN_FILE", "I2S_TLS_CA", "I2S_TLS_CERT", "I2S_TLS_KEY"):
            path = (env.get(var) or {}).get("value", "")
            src = next((volumes.get(m["name"], {}) for p, m in mounts.items()
                        if path.startswith(p.rstrip("/") + "/")), {})
            check("secret" in src, f"{where}: {var} is a file of a mounted Secret", f"got {path!r}")
        cache = (env.get("I2S_CACHE_DIR") or {}).get("value", "")
        m = mounts.get(cache)
        check(m is not None and "emptyDir" in volumes.get(m["name"], {}),
              f"{where}: I2S_CACHE_DIR ({cache}) is an emptyDir")

    # Services stay inside the cluster.
    for s in by_kind.get("Service", []):
        where = f"Service/{s['metadata']['name']}"
        check(s["spec"].get("type", "ClusterIP") == "ClusterIP" and not s["spec"].get("externalIPs"),
              f"{where}: ClusterIP only")
        check(all(p.get("port") != HEALTH_PORT for p in s["spec"].get("ports") or []),
              f"{where}: does not expose the health port")

    # NetworkPolicies.
    nps = by_kind.get("NetworkPolicy", [])
    deny = [n for n in nps
            if (n["spec"].get("podSelector") or {}).get("matchLabels") == {PART_OF[0]: PART_OF[1]}
            and set(n["spec"].get("policyTypes") or []) == {"Ingress", "Egress"}
            and not n["spec"].get("ingress") and not n["spec"].get("egress")]
    check(len(deny) == 1, f"NetworkPolicy: default deny (ingress+egress) for {PART_OF[0]}={PART_OF[1]}")
    coord = [n for n in nps
             if (n["spec"].get("podSelector") or {}).get("matchLabels") == {"app": "i2s-coordinator"}
             and "Ingress" in (n["spec"].get("policyTypes") or [])]
    check(len(coord) == 1, "NetworkPolicy: ingress policy for the coordinator")
    for n in coord:
        rules = n["spec"].get("ingress") or []
        api_rules = [r for r in rules if any(p.get("port") == API_PORT for p in r.get("ports") or [])]
        check(bool(api_rules), f"NetworkPolicy/{n['metadata']['name']}: admits port {API_PORT}")
        for r in rules:
            ports = {p.get("port") for p in r.get("ports") or []}
            check(bool(ports), f"NetworkPolicy/{n['metadata']['name']}: every rule names its ports")
            if API_PORT in ports:
                roles = set()
                ok = bool(r.get("from"))
                for peer in r.get("from") or []:
                    sel = peer.get("podSelector")
                    if sel is None or "namespaceSelector" in peer or "ipBlock" in peer:
                        ok = False
                        continue
                    roles |= {sel.get("matchLabels", {}).get(ROLE)} - {None}
                    for e in sel.get("matchExpressions") or []:
                        if e.get("key") == ROLE and e.get("operator") == "In":
                            roles |= set(e.get("values") or [])
                ok = ok and bool(roles) and roles <= {"worker", "client"}
                check(ok, f"NetworkPolicy/{n['metadata']['name']}: port {API_PORT} only from "
                          f"this namespace's pods with {ROLE} worker|client", f"got {r.get('from')}")
        check(any(HEALTH_PORT in {p.get("port") for p in r.get("ports") or []} for r in rules),
              f"NetworkPolicy/{n['metadata']['name']}: admits the health port {HEALTH_PORT} for probes")

    # Backups.
    cjs = by_kind.get("CronJob", [])
    check(len(cjs) >= 1, "CronJob: a database backup exists")
    for cj in cjs:
        where = f"CronJob/{cj['metadata']['name']}"
        _, tmpl, containers, volumes = pods[where]
        script = " ".join(" ".join(words(c)) for c in containers)
        check("coordinator backup" in script, f"{where}: runs `coordinator backup`")
        check(cj["spec"].get("concurrencyPolicy") == "Forbid", f"{where}: concurrencyPolicy Forbid")
        aff = (((tmpl.get("spec") or {}).get("affinity") or {}).get("podAffinity") or {})
        req = aff.get("requiredDuringSchedulingIgnoredDuringExecution") or []
        check(any((t.get("labelSelector") or {}).get("matchLabels") == {"app": "i2s-coordinator"}
                  and t.get("topologyKey") == "kubernetes.io/hostname" for t in req),
              f"{where}: required pod affinity to the coordinator's node (RWO volume)")
        claims = {v["persistentVolumeClaim"]["claimName"] for v in volumes.values()
                  if "persistentVolumeClaim" in v}
        if sts:
            db = f"{sts[0]['spec']['volumeClaimTemplates'][0]['metadata']['name']}-i2s-coordinator-0"
            check(db in claims, f"{where}: mounts the coordinator's claim {db}", f"got {claims}")
        check(len(claims) >= 2, f"{where}: writes to its own backup volume", f"got {claims}")
        keep = {e["name"]: e.get("value") for c in containers for e in c.get("env") or []}.get("KEEP")
        check(keep is not None and int(keep) > 1, f"{where}: keeps several dated copies (KEEP={keep})")


def check_compose(root, uid, expected_image):
    section("docker-compose.yml")
    compose = yaml.safe_load((root / "deploy/docker-compose.yml").read_text())
    services = compose.get("services") or {}
    check(bool(services), "has services")
    top_secrets = compose.get("secrets") or {}
    for name, s in services.items():
        problem = image_problem(s.get("image"), expected_image)
        check(problem is None, f"{name}: image pinned to {expected_image}", problem or "")
        check(str(s.get("user")) == f"{uid}:{uid}", f"{name}: user {uid}:{uid}", f"got {s.get('user')}")
        check(s.get("read_only") is True, f"{name}: read_only root filesystem")
        check("ALL" in (s.get("cap_drop") or []), f"{name}: cap_drop ALL")
        check("no-new-privileges:true" in (s.get("security_opt") or []), f"{name}: no-new-privileges")
        check(not s.get("privileged") and s.get("network_mode") != "host",
              f"{name}: not privileged, not host network")
        cmd = [str(x) for x in (s.get("entrypoint") or []) + (s.get("command") or [])]
        check("--insecure" not in cmd, f"{name}: no --insecure")
        for p in s.get("ports") or []:
            if isinstance(p, dict):
                ok, shown = p.get("host_ip") == "127.0.0.1", p
            else:
                ok, shown = str(p).startswith("127.0.0.1:"), p
            check(ok, f"{name}: port {shown} published on 127.0.0.1 only")
        for sec in s.get("secrets") or []:
            src = sec if isinstance(sec, str) else sec.get("source")
            check("file" in (top_secrets.get(src) or {}), f"{name}: secret {src} comes from a file")
        env = s.get("environment") or {}
        if isinstance(env, list):
            env = dict(e.split("=", 1) for e in env if "=" in e)
        url = env.get("I2S_COORDINATOR")
        if url is not None:
            check(str(url).startswith("https://"), f"{name}: I2S_COORDINATOR is https")
            check(str(env.get("I2S_TOKEN_FILE", "")).startswith("/run/secrets/"),
                  f"{name}: token from a secret file")
    c = services.get("coordinator") or {}
    cmd = [str(x) for x in c.get("command") or []]
    for flag in ("--token-file", "--tls-cert", "--tls-key", "--client-ca"):
        check(flag in cmd, f"coordinator: serve {flag}")
    check(bool((c.get("healthcheck") or {}).get("test")), "coordinator: has a healthcheck")
    check(bool(c.get("ports")), "coordinator: publishes its port (on 127.0.0.1)")


def dockerfile_uid(root):
    text = (root / "deploy/Dockerfile").read_text()
    users = re.findall(r"^USER\s+(\S+)", text, re.M)
    return text, users


def check_dockerfile(root, text, users, uid):
    section("Dockerfile")
    froms = re.findall(r"^FROM\s+(\S+)", text, re.M)
    check(bool(froms), "has FROM lines")
    for f in froms:
        image = f.split("@")[0]
        tag = image.rpartition(":")[2] if ":" in image else ""
        # A release (1.95.0, 12.11) or a dated snapshot (bookworm-20250520-slim).
        pinned = re.search(r"\d+\.\d+|\d{8}", tag) and "latest" not in tag
        check(bool(pinned), f"FROM {f}: pinned to a version tag",
              "use e.g. rust:1.95.0-bookworm, debian:12.11-slim or debian:bookworm-YYYYMMDD-slim")
    check(len(users) >= 1 and users[-1] == f"{uid}:{uid}" and uid != 0,
          f"USER is numeric non-root {uid}:{uid}", f"got {users}")
    check(re.search(rf"useradd\b[^\n]*--uid {uid}\b", text) is not None
          and re.search(rf"groupadd\b[^\n]*--gid {uid}\b", text) is not None,
          f"user and group created with fixed uid/gid {uid}")
    exposed = set()
    for line in re.findall(r"^EXPOSE\s+(.+)$", text, re.M):
        exposed |= {p.split("/")[0] for p in line.split()}
    check({str(API_PORT), str(HEALTH_PORT)} <= exposed, f"EXPOSE {API_PORT} {HEALTH_PORT}",
          f"got {sorted(exposed)}")
    check("--insecure" not in text, "no --insecure")
    ignore = root / "deploy/Dockerfile.dockerignore"
    lines = ignore.read_text().split() if ignore.exists() else []
    check("target" in lines and "deploy/secrets" in lines,
          "Dockerfile.dockerignore keeps target/ and deploy/secrets out of the build context")


def check_secrets_hygiene(root):
    section("Secrets hygiene")
    gi = root / "deploy/.gitignore"
    check(gi.exists() and "/secrets/" in gi.read_text().split(),
          "deploy/.gitignore ignores deploy/secrets/ (make-secrets.sh output)")
    leaks = []
    for f in (root / "deploy").rglob("*"):
        if f.is_file() and "secrets" not in f.relative_to(root / "deploy").parts[:1]:
            try:
                if re.search(r"-----BEGIN [A-Z ]*PRIVATE KEY-----", f.read_text()):
                    leaks.append(str(f.relative_to(root)))
            except UnicodeDecodeError:
                pass
    check(not leaks, "no private keys in deploy/ (outside the git-ignored secrets/)", f"found {leaks}")


def main():
    root = Path(sys.argv[1] if len(sys.argv) > 1 else ".").resolve()
    version = tomllib.loads((root / "Cargo.toml").read_text())["workspace"]["package"]["version"]
    expected_image = f"i2s-sweep:{version}"
    text, users = dockerfile_uid(root)
    m = re.fullmatch(r"(\d+):(\d+)", users[-1]) if users else None
    if not m or m.group(1) != m.group(2):
        print(f"FAIL: deploy/Dockerfile must end with a numeric `USER uid:gid` (uid = gid); got {users}")
        return 1
    uid = int(m.group(1))
    print(f"image {expected_image}, user {uid}:{uid} (from Cargo.toml and deploy/Dockerfile)")
    check_dockerfile(root, text, users, uid)
    check_k8s(root, uid, expected_image)
    check_compose(root, uid, expected_image)
    check_secrets_hygiene(root)
    print()
    if failed:
        print(f"hardening: {len(failed)} of {passed + len(failed)} checks FAILED:")
        for f in failed:
            print(f"  - {f}")
        return 1
    print(f"hardening: all {passed} checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
