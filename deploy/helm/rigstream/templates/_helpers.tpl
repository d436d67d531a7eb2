{{/* The release's name for every object. */}}
{{- define "rigstream.fullname" -}}
{{- printf "%s-rigstream" .Release.Name | trunc 63 | trimSuffix "-" -}}
{{- end -}}

{{/* Labels on every object. */}}
{{- define "rigstream.labels" -}}
app.kubernetes.io/name: rigstream
app.kubernetes.io/instance: {{ .Release.Name }}
app.kubernetes.io/version: {{ .Chart.AppVersion | quote }}
helm.sh/chart: {{ printf "%s-%s" .Chart.Name .Chart.Version }}
{{- end -}}

{{/* The Secret holding the store's connection string. */}}
{{- define "rigstream.storeSecret" -}}
{{- if .Values.store.existingSecret -}}
{{ .Values.store.existingSecret }}
{{- else -}}
{{ include "rigstream.fullname" . }}-store
{{- end -}}
{{- end -}}

{{/* Environment shared by sims and edges. */}}
{{- define "rigstream.env" -}}
- name: RIGSTREAM_NATS
  value: {{ .Values.nats.url | quote }}
- name: RIGSTREAM_STORE_URL
  valueFrom:
    secretKeyRef:
      name: {{ include "rigstream.storeSecret" . }}
      key: {{ .Values.store.key }}
- name: RIGSTREAM_NO_DEMO
  value: "true"
- name: RIGSTREAM_NAME
  valueFrom:
    fieldRef:
      fieldPath: metadata.name
{{- end -}}

{{/* The container's security settings: the image's non-root user, nothing else. */}}
{{- define "rigstream.securityContext" -}}
runAsNonRoot: true
runAsUser: 10001
runAsGroup: 10001
allowPrivilegeEscalation: false
readOnlyRootFilesystem: true
capabilities:
  drop: ["ALL"]
{{- end -}}
