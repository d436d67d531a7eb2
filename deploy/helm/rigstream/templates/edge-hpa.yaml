apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: {{ include "rigstream.fullname" . }}-edge
  labels:
    {{- include "rigstream.labels" . | nindent 4 }}
    app.kubernetes.io/component: edge
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: {{ include "rigstream.fullname" . }}-edge
  minReplicas: {{ .Values.edges.autoscaling.minReplicas }}
  maxReplicas: {{ .Values.edges.autoscaling.maxReplicas }}
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: {{ .Values.edges.autoscaling.targetCPUUtilizationPercentage }}
