# One coordinator (SQLite on a volume) and a scalable pool of workers, with TLS, mutual TLS
# and tokens as in Kubernetes.
#
# 1. Credentials (once): deploy/make-secrets.sh
#    writes deploy/secrets/ (git-ignored): a CA, certificates, and the token files
#    `tokens` (the coordinator's: `worker <t>` / `client <t>`), worker.token, client.token.
#    They are bind-mounted below as compose secrets under /run/secrets/.
# 2. docker compose -f deploy/docker-compose.yml up --build --scale worker=4
# 3. Submit and watch from the `client` service (same network, client token and cert):
#    docker compose -f deploy/docker-compose.yml run --rm client \
#        submit --input-root /opt/i2s-sweep /opt/i2s-sweep/studies/validation.toml
#    docker compose -f deploy/docker-compose.yml run --rm client status
#    or from this machine through the port published on 127.0.0.1 only:
#    I2S_TOKEN_FILE=deploy/secrets/client.token I2S_TLS_CA=deploy/secrets/ca.crt \
#    I2S_TLS_CERT=deploy/secrets/client.crt I2S_TLS_KEY=deploy/secrets/client.key \
#        coordinator status --coordinator https://localhost:7070
name: i2s-sweep

# Shared hardening: the image's non-root user, read-only root filesystem (writes go to
# volumes and a small /tmp), no capabilities, no setuid escalation.
x-hardened: &hardened
  image: i2s-sweep:0.1.0
  user: "10001:10001"
  read_only: true
  cap_drop: ["ALL"]
  security_opt: ["no-new-privileges:true"]
  tmpfs: ["/tmp:size=64m"]
  stop_signal: SIGINT # both binaries stop gracefully on it (see deploy/Dockerfile)

services:
  coordinator:
    <<: *hardened
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    command:
      - coordinator
      - serve
      - --db
      - /var/lib/i2s/i2s-sweep.db
      - --listen
      - 0.0.0.0:7070
      - --health-listen
      - 127.0.0.1:7071 # for the healthcheck inside the container only
      - --token-file
      - /run/secrets/coordinator_tokens
      - --tls-cert
      - /run/secrets/coordinator_crt
      - --tls-key
      - /run/secrets/coordinator_key
      - --client-ca
      - /run/secrets/ca_crt
    secrets: [coordinator_tokens, coordinator_crt, coordinator_key, ca_crt]
    volumes:
      - i2s-db:/var/lib/i2s
    # Only this machine can reach the coordinator; other hosts need an SSH tunnel.
    ports:
      - "127.0.0.1:7070:7070"
    networks: [frontend, backend]
    # The image has no gRPC health client: this checks that the health listener accepts
    # connections (Kubernetes' probes ask the gRPC health service itself).
    healthcheck:
      test: ["CMD", "bash", "-c", "exec 3<>/dev/tcp/127.0.0.1/7071"]
      interval: 10s
      timeout: 3s
      retries: 3
      start_period: 60s
    deploy:
      resources:
        limits: { cpus: "2", memory: 2g }
    restart: unless-stopped

  worker:
    <<: *hardened
    depends_on:
      coordinator: { condition: service_healthy }
    command: ["worker"]
    environment:
      I2S_COORDINATOR: https://coordinator:7070
      I2S_TLS_DOMAIN: coordinator
      I2S_TLS_CA: /run/secrets/ca_crt
      I2S_TLS_CERT: /run/secrets/worker_crt
      I2S_TLS_KEY: /run/secrets/worker_key
      I2S_TOKEN_FILE: /run/secrets/worker_token
      I2S_THREADS: "2"
      I2S_CACHE_DIR: /tmp/i2s-cache # inputs are small; discarded with the container
    tmpfs: ["/tmp:size=512m"]
    secrets: [worker_token, worker_crt, worker_key, ca_crt]
    networks: [backend] # internal: workers reach the coordinator and nothing else
    stop_grace_period: 2m # time to finish or release leased jobs
    deploy:
      resources:
        limits: { cpus: "2", memory: 2g }
    restart: unless-stopped

  # `docker compose run --rm client <status|submit|watch|cancel> …` (not started by `up`).
  client:
    <<: *hardened
    profiles: ["client"]
    depends_on:
      coordinator: { condition: service_healthy }
    entrypoint: ["coordinator"]
    command: ["status"]
    environment:
      I2S_COORDINATOR: https://coordinator:7070
      I2S_TLS_DOMAIN: coordinator
      I2S_TLS_CA: /run/secrets/ca_crt
      I2S_TLS_CERT: /run/secrets/client_crt
      I2S_TLS_KEY: /run/secrets/client_key
      I2S_TOKEN_FILE: /run/secrets/client_token
    secrets: [client_token, client_crt, client_key, ca_crt]
    networks: [backend]

networks:
  frontend: {}
  backend:
    internal: true # no route out of the host

volumes:
  i2s-db: {}

# Files made by deploy/make-secrets.sh (paths relative to this file). They are
# bind-mounted, so the container user 10001 must be able to read them: the script makes
# them 10001-owned 0400 when run as root, else 0644 in a 0700 folder (see the script).
secrets:
  coordinator_tokens: { file: ./secrets/tokens }
  coordinator_crt: { file: ./secrets/coordinator.crt }
  coordinator_key: { file: ./secrets/coordinator.key }
  ca_crt: { file: ./secrets/ca.crt }
  worker_token: { file: ./secrets/worker.token }
  worker_crt: { file: ./secrets/worker.crt }
  worker_key: { file: ./secrets/worker.key }
  client_token: { file: ./secrets/client.token }
  client_crt: { file: ./secrets/client.crt }
  client_key: { file: ./secrets/client.key }
