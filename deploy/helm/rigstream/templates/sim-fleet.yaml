# Sims own scenes (leases in the shared store) and are placed and health-checked by Agones:
# each marks itself Ready through the SDK sidecar, pings Health every 2 s, and keeps the
# `scenes` counter at the scenes it runs. Clients never connect to a sim (edges reach them
# over NATS), so the GameServer's port is for metrics only (portPolicy None: no host port).
apiVersion: agones.dev/v1
kind: Fleet
metadata:
  name: {{ include "rigstream.fullname" . }}-sim
  labels:
    {{- include "rigstream.labels" . | nindent 4 }}
    app.kubernetes.io/component: sim
spec:
  replicas: {{ .Values.sims.replicas }}
  scheduling: Packed
  strategy:
    type: RollingUpdate
  template:
    metadata:
      labels:
        {{- include "rigstream.labels" . | nindent 8 }}
        app.kubernetes.io/component: sim
    spec:
      ports:
        - name: http
          portPolicy: None
          containerPort: {{ .Values.service.httpPort }}
          protocol: TCP
      health:
        disabled: false
        initialDelaySeconds: 10
        periodSeconds: 5
        failureThreshold: 3
      counters:
        scenes:
          count: 0
          capacity: {{ .Values.sims.scenesCapacity }}
      template:
        metadata:
          labels:
            {{- include "rigstream.labels" . | nindent 12 }}
            app.kubernetes.io/component: sim
          annotations:
            prometheus.io/scrape: "true"
            prometheus.io/port: {{ .Values.service.httpPort | quote }}
        spec:
          containers:
            - name: sim
              image: "{{ .Values.image.repository }}:{{ .Values.image.tag }}"
              imagePullPolicy: {{ .Values.image.pullPolicy }}
              args: ["sim"]
              env:
                {{- include "rigstream.env" . | nindent 16 }}
                - name: RIGSTREAM_DATA_DIR
                  value: /var/lib/rigstream/data
              ports:
                - name: http
                  containerPort: {{ .Values.service.httpPort }}
              readinessProbe:
                httpGet: { path: /readyz, port: http }
                periodSeconds: 5
              resources:
                {{- toYaml .Values.sims.resources | nindent 16 }}
              securityContext:
                {{- include "rigstream.securityContext" . | nindent 16 }}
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
