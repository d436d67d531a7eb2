# rigstream's chart values. NATS and PostgreSQL are not part of the chart: name existing
# ones here (chart dependencies would need a chart repository).

image:
  repository: rigstream
  tag: "0.1.0"
  pullPolicy: IfNotPresent

# The NATS servers every sim and edge connects to (comma separated).
nats:
  url: nats://nats:4222

# The shared PostgreSQL store: a Secret holding the connection string under `key`
# (`existingSecret`), or a connection string the chart puts in a Secret of its own (`url`).
store:
  existingSecret: ""
  key: store-url
  url: ""

# Sims: an Agones Fleet of GameServers. Each keeps the `scenes` counter at the scenes it runs.
sims:
  replicas: 2
  scenesCapacity: 100
  resources:
    requests: { cpu: "1", memory: 1Gi }
    limits: { memory: 4Gi }

# Edges: a Deployment behind a Service, scaled on CPU.
edges:
  replicas: 2
  autoscaling:
    minReplicas: 2
    maxReplicas: 10
    targetCPUUtilizationPercentage: 70
  resources:
    requests: { cpu: 500m, memory: 256Mi }
    limits: { memory: 1Gi }
  # Allowed WebSocket origins of the browser viewer.
  allowedOrigins: "*"

service:
  type: ClusterIP
  httpPort: 8080
  grpcPort: 50051
