# Edges are stateless: any one serves any client (tickets, tokens and scenes are in the
# shared store; each scene is reached on its owning sim over NATS).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: {{ include "rigstream.fullname" . }}-edge
  labels:
    {{- include "rigstream.labels" . | nindent 4 }}
    app.kubernetes.io/component: edge
spec:
  replicas: {{ .Values.edges.replicas }}
  selector:
    matchLabels:
      app.kubernetes.io/instance: {{ .Release.Name }}
      app.kubernetes.io/component: edge
  template:
    metadata:
      labels:
        {{- include "rigstream.labels" . | nindent 8 }}
        app.kubernetes.io/component: edge
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: {{ .Values.service.httpPort | quote }}
    spec:
      terminationGracePeriodSeconds: 20
      containers:
        - name: edge
          image: "{{ .Values.image.repository }}:{{ .Values.image.tag }}"
          imagePullPolicy: {{ .Values.image.pullPolicy }}
          args: ["edge"]
          env:
            {{- include "rigstream.env" . | nindent 12 }}
            - name: RIGSTREAM_DATA_DIR
              value: /var/lib/rigstream/data
            - name: RIGSTREAM_ALLOWED_ORIGINS
              value: {{ .Values.edges.allowedOrigins | quote }}
          ports:
            - name: http
              containerPort: {{ .Values.service.httpPort }}
            - name: grpc
              containerPort: {{ .Values.service.grpcPort }}
          readinessProbe:
            httpGet: { path: /readyz, port: http }
            periodSeconds: 5
          livenessProbe:
            httpGet: { path: /healthz, port: http }
            periodSeconds: 10
          resources:
            {{- toYaml .Values.edges.resources | nindent 12 }}
          securityContext:
            {{- include "rigstream.securityContext" . | nindent 12 }}
          volumeMounts:
            - name: data
              mountPath: /var/lib/rigstream/data
            # The root file system is read-only; temporary files go here.
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: data
          emptyDir: {}
        - name: tmp
          emptyDir: {}
