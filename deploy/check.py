#!/usr/bin/env python3
"""What a schema cannot see in deploy/k8s/*.yaml, docker-compose.yml and the
Dockerfile: that they fit the binary and each other.

    python3 deploy/check.py target/release/homogenizer

- every HOMOGENIZER_* variable is one the binary reads, and every argument
  a flag of the subcommand it is given to (from the binary's --help);
- no database URL on a command line;
- terminationGracePeriodSeconds / stop_grace_period above the grace period;
- probes on /healthz or /readyz, on a port the container declares and the
  process binds;
- selectors match the pod labels, a Service's targetPort is a named port,
  Secret references exist in secret.example.yaml, the HPA scales a
  Deployment on a metric that /metrics of a running server exports;
- the kustomization lists files that exist.

Exit status 1 with every problem on stderr. Needs PyYAML.
"""

from __future__ import annotations

import re
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any, Dict, Iterator, List, Set, Tuple

import yaml

ROOT = Path(__file__).resolve().parents[1]
K8S = ROOT / "deploy" / "k8s"
problems: List[str] = []


def problem(where: str, what: str) -> None:
    problems.append(f"{where}: {what}")


def cli(binary: str, sub: str) -> Tuple[Set[str], Set[str]]:
    """The flags and the environment variables of a subcommand, from its --help."""
    text = subprocess.run([binary, sub, "--help"], check=True, capture_output=True, text=True).stdout
    return set(re.findall(r"(--[a-z][a-z0-9-]*)", text)), set(re.findall(r"env: (HOMOGENIZER_[A-Z_]+)", text))


def seconds(value: Any) -> float:
    """Seconds of a number or a compose duration ("40s", "1m30s")."""
    if isinstance(value, (int, float)):
        return float(value)
    total = 0.0
    for n, unit in re.findall(r"([0-9.]+)(h|ms|m|s|us)", str(value)):
        total += float(n) * {"h": 3600, "m": 60, "s": 1, "ms": 1e-3, "us": 1e-6}[unit]
    return total


def port_of(bind: str) -> int:
    return int(bind.rsplit(":", 1)[1])


def check_process(where: str, args: List[str], env: Dict[str, str], flags: Dict[str, Tuple[Set[str], Set[str]]]) -> str:
    """Checks a command line and its environment against the binary; returns the subcommand."""
    if not args or args[0] not in flags:
        problem(where, f"arguments {args} do not start with a subcommand of {sorted(flags)}")
        return ""
    sub = args[0]
    known_flags, known_env = flags[sub]
    for a in args[1:]:
        if a.startswith("--") and a.split("=", 1)[0] not in known_flags:
            problem(where, f"`{sub}` has no flag {a}")
        if "postgres://" in a or "postgresql://" in a:
            problem(where, "a database URL on the command line (visible in ps); use HOMOGENIZER_DATABASE_FILE or a Secret")
    for name in env:
        if name.startswith("HOMOGENIZER_") and name not in known_env:
            problem(where, f"`{sub}` reads no {name}")
    return sub


def grace(args: List[str], env: Dict[str, str]) -> float:
    if "--grace-period" in args:
        return float(args[args.index("--grace-period") + 1])
    return float(env.get("HOMOGENIZER_GRACE_PERIOD", 30))


def documents() -> Iterator[Tuple[str, Dict[str, Any]]]:
    for path in sorted(K8S.glob("*.yaml")):
        if path.name == "kustomization.yaml":
            continue
        for doc in yaml.safe_load_all(path.read_text()):
            if doc:
                yield f"{path.relative_to(ROOT)} {doc['kind']}/{doc['metadata']['name']}", doc


def check_k8s(flags: Dict[str, Tuple[Set[str], Set[str]]], exported: Set[str]) -> None:
    docs = list(documents())
    secrets = {
        (d["metadata"]["name"], key)
        for _, d in docs
        if d["kind"] == "Secret"
        for key in {**d.get("data", {}), **d.get("stringData", {})}
    }
    deployments = {d["metadata"]["name"]: d for _, d in docs if d["kind"] == "Deployment"}
    for where, d in docs:
        kind = d["kind"]
        if kind in ("Deployment", "Job"):
            template = d["spec"]["template"]
            labels = template["metadata"].get("labels", {})
            if kind == "Deployment":
                selector = d["spec"]["selector"]["matchLabels"]
                if any(labels.get(k) != v for k, v in selector.items()):
                    problem(where, f"selector {selector} does not match the pod labels {labels}")
            pod = template["spec"]
            for c in pod["containers"]:
                env: Dict[str, str] = {}
                for e in c.get("env", []):
                    if "value" in e:
                        env[e["name"]] = str(e["value"])
                    else:
                        env[e["name"]] = "<from>"
                        ref = e.get("valueFrom", {}).get("secretKeyRef")
                        if ref and (ref["name"], ref["key"]) not in secrets:
                            problem(where, f"{e['name']} refers to Secret {ref['name']} key {ref['key']}, not in secret.example.yaml")
                args = [str(a) for a in c.get("args", [])]
                if "command" in c:
                    problem(where, "sets `command`: the image's entrypoint is the binary, give `args`")
                sub = check_process(f"{where} container {c['name']}", args, env, flags)
                if sub in ("serve", "worker"):
                    limit = pod.get("terminationGracePeriodSeconds", 30)
                    if not limit > grace(args, env):
                        problem(where, f"terminationGracePeriodSeconds {limit} is not above the grace period {grace(args, env)} s")
                    ports = {p.get("name"): p["containerPort"] for p in c.get("ports", [])}
                    bind = env.get("HOMOGENIZER_METRICS_BIND" if sub == "worker" else "HOMOGENIZER_BIND")
                    if bind is None or port_of(bind) not in ports.values():
                        problem(where, f"the process binds {bind}, not a declared container port {sorted(ports.values())}")
                    for probe in ("readinessProbe", "livenessProbe", "startupProbe"):
                        get = c.get(probe, {}).get("httpGet")
                        if get is None:
                            problem(where, f"no {probe} httpGet")
                            continue
                        if get["path"] not in ("/healthz", "/readyz"):
                            problem(where, f"{probe} on {get['path']}, which the server does not serve")
                        port = ports.get(get["port"], get["port"])
                        if bind is not None and port != port_of(bind):
                            problem(where, f"{probe} on port {get['port']}, the process listens on {bind}")
                    if "requests" not in c.get("resources", {}):
                        problem(where, "no resource requests")
        elif kind == "Service":
            selector = d["spec"]["selector"]
            matched = [
                dep for dep in deployments.values()
                if all(dep["spec"]["template"]["metadata"]["labels"].get(k) == v for k, v in selector.items())
            ]
            if not matched:
                problem(where, f"selector {selector} matches no Deployment's pods")
            for p in d["spec"]["ports"]:
                names = {cp.get("name") for dep in matched for c in dep["spec"]["template"]["spec"]["containers"] for cp in c.get("ports", [])}
                if isinstance(p["targetPort"], str) and p["targetPort"] not in names:
                    problem(where, f"targetPort {p['targetPort']} is no named port of its pods ({sorted(n for n in names if n)})")
        elif kind == "HorizontalPodAutoscaler":
            target = d["spec"]["scaleTargetRef"]
            if target["kind"] != "Deployment" or target["name"] not in deployments:
                problem(where, f"scales {target['kind']}/{target['name']}, not a Deployment here")
            for m in d["spec"]["metrics"]:
                name = m.get(m["type"].lower(), {}).get("metric", {}).get("name")
                if name is not None and name not in exported:
                    problem(where, f"metric {name} is not exported by /metrics ({sorted(exported)})")
    kustomization = yaml.safe_load((K8S / "kustomization.yaml").read_text())
    for r in kustomization["resources"]:
        if not (K8S / r).is_file():
            problem("deploy/k8s/kustomization.yaml", f"lists {r}, which does not exist")


def check_compose(flags: Dict[str, Tuple[Set[str], Set[str]]]) -> None:
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    for name, service in compose["services"].items():
        where = f"docker-compose.yml service {name}"
        if service.get("image", "").startswith("postgres"):
            env = service.get("environment", {})
            if "POSTGRES_PASSWORD" in env:
                problem(where, "POSTGRES_PASSWORD in the environment; use POSTGRES_PASSWORD_FILE")
            continue
        env = {k: str(v) for k, v in service.get("environment", {}).items()}
        args = [str(a) for a in service.get("command", [])]
        sub = check_process(where, args, env, flags)
        if sub in ("serve", "worker") and not seconds(service.get("stop_grace_period", "10s")) > grace(args, env):
            problem(where, f"stop_grace_period {service.get('stop_grace_period')} is not above the grace period")
        for secret_file in [v for k, v in env.items() if k.endswith("_FILE")]:
            if not any(secret_file == f"/run/secrets/{s}" for s in service.get("secrets", [])):
                problem(where, f"{secret_file} is not one of the service's secrets {service.get('secrets', [])}")
        image_env = set(re.findall(r"\b(HOMOGENIZER_[A-Z_]+)=", (ROOT / "Dockerfile").read_text()))
        given = set(env) | image_env
        if {"HOMOGENIZER_DATABASE", "HOMOGENIZER_DATABASE_FILE"} <= given:
            problem(where, "HOMOGENIZER_DATABASE and HOMOGENIZER_DATABASE_FILE both set (with the image's ENV): the binary refuses both")
    images = {s.get("image") for s in compose["services"].values() if "build" in s}
    builders = [n for n, s in compose["services"].items() if "build" in s]
    if len(builders) != 1:
        problem("docker-compose.yml", f"the image is built by {builders or 'no service'}; one service builds it")
    for name, s in compose["services"].items():
        if "build" not in s and s.get("image") in images and s.get("pull_policy") != "never":
            problem(f"docker-compose.yml service {name}", "runs the built image: pull_policy: never (it is not in a registry)")


def check_dockerfile(flags: Dict[str, Tuple[Set[str], Set[str]]]) -> None:
    text = (ROOT / "Dockerfile").read_text()
    for name in re.findall(r"\b(HOMOGENIZER_[A-Z_]+)=", text):
        if name not in flags["serve"][1]:
            problem("Dockerfile", f"ENV {name} is not read by `homogenizer serve`")
    if "--locked" not in text:
        problem("Dockerfile", "cargo builds without --locked")


def exported_metrics(binary: str) -> Set[str]:
    """The metric names of a running server's /metrics."""
    with tempfile.TemporaryDirectory() as tmp:
        server = subprocess.Popen(
            [binary, "serve", "--bind", "127.0.0.1:0", "--database", f"{tmp}/jobs.db", "--role", "api"],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
        )
        try:
            assert server.stdout is not None
            line = server.stdout.readline()
            url = line.strip().removeprefix("listening on ")
            deadline = time.monotonic() + 20
            while True:
                try:
                    text = urllib.request.urlopen(f"{url}/metrics", timeout=5).read().decode()
                    break
                except OSError:
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(0.1)
        finally:
            server.terminate()
            server.wait(timeout=30)
    return set(re.findall(r"^# TYPE (\S+)", text, re.M))


def main() -> int:
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    binary = sys.argv[1]
    flags = {sub: cli(binary, sub) for sub in ("serve", "worker", "migrate")}
    exported = exported_metrics(binary)
    check_k8s(flags, exported)
    check_compose(flags)
    check_dockerfile(flags)
    for p in problems:
        print(p, file=sys.stderr)
    print(f"deploy/check.py: {len(problems)} problems")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
