apiVersion: v2
name: rigstream
description: rigstream on Kubernetes — sims as an Agones Fleet, stateless edges as a Deployment with an HPA; NATS and PostgreSQL are existing ones named in the values.
type: application
version: 0.1.0
appVersion: "0.1.0"
kubeVersion: ">=1.28.0-0"
