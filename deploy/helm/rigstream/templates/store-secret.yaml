{{- if not .Values.store.existingSecret }}
{{- if not .Values.store.url }}
{{- fail "set store.existingSecret (a Secret with the PostgreSQL connection string) or store.url" }}
{{- end }}
apiVersion: v1
kind: Secret
metadata:
  name: {{ include "rigstream.fullname" . }}-store
  labels:
    {{- include "rigstream.labels" . | nindent 4 }}
type: Opaque
stringData:
  {{ .Values.store.key }}: {{ .Values.store.url | quote }}
{{- end }}
