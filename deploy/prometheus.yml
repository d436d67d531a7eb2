# Prometheus for deploy/compose.yaml: every rigstream process serves /metrics on its HTTP port.
global:
  scrape_interval: 5s
scrape_configs:
  - job_name: rigstream
    static_configs:
      - targets: ["sim-1:8080", "sim-2:8080", "edge-1:8080", "edge-2:8080"]
