# grn-control on one Docker host: a Zenoh router, the coordinator (its SQLite store in a volume) and workers, on
# a site made first (mutual TLS, each role's rights enforced by the router; compose/site is mounted read-only):
#
#   grn site init compose/site --router-host router --router-host localhost
#   docker compose -f compose/docker-compose.yml up -d --build --scale worker=8
#
# Written in JSON, which is YAML, so that tests/test_compose.py reads it without PyYAML (only these
# whole-line comments are not JSON). compose/README.md explains it, and how to add workers on other hosts.
# The coordinator and the workers run in Zenoh client mode: everything goes through the router, which a
# peer on another host (or behind NAT) would otherwise have to bypass with direct links to the coordinator.
# They start once the router accepts connections (a coordinator whose client-mode session finds no router
# exits and the restart policy brings it back; a worker waits for the router). Valid for Compose v2 and for
# docker-compose 1.29: no top-level "name", no healthcheck "start_interval" (1.29 rejects both).
{
  "services": {
    "router": {
      "build": {"context": "..", "dockerfile": "compose/Dockerfile"},
      "image": "grn-control:latest",
      "command": ["router", "--site", "/site"],
      "ports": ["7447:7447"],
      "volumes": ["./site:/site:ro"],
      "healthcheck": {
        "test": ["CMD", "python", "-c", "import socket; socket.create_connection(('127.0.0.1', 7447), 2)"],
        "interval": "5s", "timeout": "5s", "start_period": "30s", "retries": 3
      },
      "restart": "unless-stopped"
    },
    "coordinator": {
      "build": {"context": "..", "dockerfile": "compose/Dockerfile"},
      "image": "grn-control:latest",
      "command": ["coordinator", "--site", "/site", "--db", "/data/grn.sqlite", "--lease", "30"],
      "environment": {"GRN_NAMESPACE": "${GRN_NAMESPACE:-default}"},
      "volumes": ["grn-data:/data", "./site:/site:ro"],
      "depends_on": {"router": {"condition": "service_healthy"}},
      "healthcheck": {
        "test": ["CMD", "grn", "status", "--site", "/site"],
        "interval": "30s", "timeout": "15s", "start_period": "20s", "retries": 3
      },
      "stop_grace_period": "30s",
      "restart": "unless-stopped"
    },
    "worker": {
      "build": {"context": "..", "dockerfile": "compose/Dockerfile"},
      "image": "grn-control:latest",
      "command": ["worker", "--site", "/site", "--jobs", "1"],
      "environment": {"GRN_NAMESPACE": "${GRN_NAMESPACE:-default}"},
      "volumes": ["./site:/site:ro"],
      "depends_on": {"router": {"condition": "service_healthy"}},
      "restart": "unless-stopped"
    }
  },
  "volumes": {"grn-data": {"name": "grn-data"}}
}
