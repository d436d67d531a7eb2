"""Writes the JSON schemas deploy/check.sh validates against, offline (kubeconform fetches
schemas from the network by default; these machines cannot reach it).

    .venv/bin/python deploy/schemas/vendor.py [--agones-crds install.yaml]

Sources, each a pinned Go module fetched with `go mod download -json` (the module proxy is
reachable where the registries are):
- Kubernetes kinds the chart renders (Deployment, Service, Secret, HorizontalPodAutoscaler,
  and the PodTemplateSpec a Fleet holds): `api/openapi-spec/swagger.json` of
  k8s.io/kubernetes@K8S_VERSION, each kind made standalone (every `$ref` inlined) and strict
  (`additionalProperties: false` on every object with properties), as kubeconform's
  `-strict` schemas are, named `{kind}-{group}-{version}.json` as kubeconform looks for them.
- The Compose specification: `schema/compose-spec.json` of
  github.com/compose-spec/compose-go/v2@COMPOSE_GO_VERSION.
- Agones's Fleet: with `--agones-crds`, the `Fleet` CRD's `openAPIV3Schema` of an Agones
  release's `install/yaml/install.yaml` (download it from the Agones release you run; its
  module is not served here). Without it, `fleet-agones-v1.json` is the subset of the Fleet's
  documented fields this chart uses (replicas, scheduling, strategy, and the GameServer
  template's ports, health, counters, lists and pod template), strict, with the pod template
  checked as a Kubernetes PodTemplateSpec.
"""

import argparse
import copy
import json
import pathlib
import shutil
import subprocess

K8S_VERSION = "v1.34.2"
COMPOSE_GO_VERSION = "v2.16.2"
HERE = pathlib.Path(__file__).resolve().parent

KINDS = [
    ("io.k8s.api.apps.v1.Deployment", "deployment-apps-v1.json"),
    ("io.k8s.api.core.v1.Service", "service-v1.json"),
    ("io.k8s.api.core.v1.Secret", "secret-v1.json"),
    ("io.k8s.api.autoscaling.v2.HorizontalPodAutoscaler", "horizontalpodautoscaler-autoscaling-v2.json"),
]
INT_OR_STRING = {"oneOf": [{"type": "string"}, {"type": "integer"}]}
# Kubernetes writes these as strings in its spec, but accepts numbers too.
LOOSE = {
    "io.k8s.apimachinery.pkg.api.resource.Quantity": {"oneOf": [{"type": "string"}, {"type": "number"}]},
    "io.k8s.apimachinery.pkg.util.intstr.IntOrString": INT_OR_STRING,
}


def module_dir(module: str) -> pathlib.Path:
    out = subprocess.run(["go", "mod", "download", "-json", module], check=True, capture_output=True, text=True)
    info = json.loads(out.stdout)
    if "Error" in info:
        raise SystemExit(f"{module}: {info['Error']}")
    return pathlib.Path(info["Dir"])


def standalone(schema: dict, definitions: dict, seen: tuple = ()) -> dict:
    """The schema with every `$ref` inlined and every object with properties strict."""
    if isinstance(schema, list):
        return [standalone(s, definitions, seen) for s in schema]
    if not isinstance(schema, dict):
        return schema
    ref = schema.get("$ref")
    if ref:
        name = ref.rsplit("/", 1)[-1]
        if name in LOOSE:
            return copy.deepcopy(LOOSE[name])
        if name in seen:  # recursive types: left open
            return {}
        return standalone(definitions[name], definitions, seen + (name,))
    out = {k: standalone(v, definitions, seen) for k, v in schema.items() if not k.startswith("x-kubernetes")}
    if out.get("format") == "int-or-string":
        return copy.deepcopy(INT_OR_STRING)
    if "properties" in out and "additionalProperties" not in out:
        out["additionalProperties"] = False
    return out


def kind_schema(name: str, definitions: dict) -> dict:
    d = definitions[name]
    s = standalone(d, definitions)
    gvk = d.get("x-kubernetes-group-version-kind", [{}])[0]
    group, version, kind = gvk.get("group", ""), gvk.get("version", ""), gvk.get("kind", "")
    api = f"{group}/{version}" if group else version
    s["properties"]["apiVersion"] = {"type": "string", "enum": [api]}
    s["properties"]["kind"] = {"type": "string", "enum": [kind]}
    s["$schema"] = "http://json-schema.org/schema#"
    return s


def fleet_subset(pod_template: dict) -> dict:
    """The Agones Fleet fields the chart uses, strict (see the module docs)."""

    def obj(props: dict, required=()) -> dict:
        return {"type": "object", "properties": props, "additionalProperties": False, "required": list(required)}

    port = obj(
        {
            "name": {"type": "string"},
            "portPolicy": {"type": "string", "enum": ["Dynamic", "Static", "Passthrough", "None"]},
            "container": {"type": "string"},
            "containerPort": {"type": "integer", "minimum": 1, "maximum": 65535},
            "hostPort": {"type": "integer"},
            "protocol": {"type": "string", "enum": ["UDP", "TCP", "TCPUDP"]},
        }
    )
    counter = obj({"count": {"type": "integer", "minimum": 0}, "capacity": {"type": "integer", "minimum": 0}})
    lst = obj({"capacity": {"type": "integer", "minimum": 0}, "values": {"type": "array", "items": {"type": "string"}}})
    gs_spec = obj(
        {
            "container": {"type": "string"},
            "ports": {"type": "array", "items": port},
            "health": obj(
                {
                    "disabled": {"type": "boolean"},
                    "initialDelaySeconds": {"type": "integer", "minimum": 0},
                    "periodSeconds": {"type": "integer", "minimum": 1},
                    "failureThreshold": {"type": "integer", "minimum": 1},
                }
            ),
            "scheduling": {"type": "string", "enum": ["Packed", "Distributed"]},
            "counters": {"type": "object", "additionalProperties": counter},
            "lists": {"type": "object", "additionalProperties": lst},
            "template": pod_template,
        },
        required=["template"],
    )
    meta = {"type": "object"}
    return {
        "$schema": "http://json-schema.org/schema#",
        **obj(
            {
                "apiVersion": {"type": "string", "enum": ["agones.dev/v1"]},
                "kind": {"type": "string", "enum": ["Fleet"]},
                "metadata": meta,
                "spec": obj(
                    {
                        "replicas": {"type": "integer", "minimum": 0},
                        "scheduling": {"type": "string", "enum": ["Packed", "Distributed"]},
                        "strategy": obj({"type": {"type": "string", "enum": ["RollingUpdate", "Recreate"]}, "rollingUpdate": {"type": "object"}}),
                        "template": obj({"metadata": meta, "spec": gs_spec}, required=["spec"]),
                    },
                    required=["template"],
                ),
            },
            required=["apiVersion", "kind", "spec"],
        ),
    }


def agones_fleet(crds: pathlib.Path) -> dict:
    import yaml

    for doc in yaml.safe_load_all(crds.read_text()):
        if doc and doc.get("kind") == "CustomResourceDefinition" and doc["spec"]["names"]["kind"] == "Fleet":
            version = next(v for v in doc["spec"]["versions"] if v["name"] == "v1")
            s = standalone(version["schema"]["openAPIV3Schema"], {})
            s["$schema"] = "http://json-schema.org/schema#"
            return s
    raise SystemExit(f"{crds}: no Fleet CRD")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agones-crds", type=pathlib.Path, help="an Agones release's install.yaml")
    args = ap.parse_args()
    k8s = module_dir(f"k8s.io/kubernetes@{K8S_VERSION}")
    definitions = json.loads((k8s / "api/openapi-spec/swagger.json").read_text())["definitions"]
    for name, file in KINDS:
        (HERE / file).write_text(json.dumps(kind_schema(name, definitions), indent=1, sort_keys=True) + "\n")
    pod_template = standalone(definitions["io.k8s.api.core.v1.PodTemplateSpec"], definitions)
    fleet = agones_fleet(args.agones_crds) if args.agones_crds else fleet_subset(pod_template)
    (HERE / "fleet-agones-v1.json").write_text(json.dumps(fleet, indent=1, sort_keys=True) + "\n")
    compose = module_dir(f"github.com/compose-spec/compose-go/v2@{COMPOSE_GO_VERSION}")
    shutil.copyfile(compose / "schema/compose-spec.json", HERE / "compose-spec.json")
    (HERE / "SOURCES").write_text(
        f"k8s.io/kubernetes@{K8S_VERSION} api/openapi-spec/swagger.json\n"
        f"github.com/compose-spec/compose-go/v2@{COMPOSE_GO_VERSION} schema/compose-spec.json\n"
        + (f"Agones Fleet CRD from {args.agones_crds.name}\n" if args.agones_crds else "Agones Fleet: the chart's subset (vendor.py fleet_subset)\n")
    )


if __name__ == "__main__":
    main()
