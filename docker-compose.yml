# Several nodes of the job service on one PostgreSQL database
# (README.md, "Scale-out"): one API node on port 8080, two workers (one
# service, two replicas), all from one image built from the Dockerfile.
#
# Not run: no container engine on the dev machine or in CI. CI checks this
# file against the Compose Specification's JSON schema and checks what the
# services pass the binary (tests/deploy.rs); see README "Deployment".
#
#   mkdir -p secrets && umask 077
#   openssl rand -hex 24 > secrets/postgres_password
#   printf 'postgres://homogenizer:%s@postgres:5432/homogenizer' "$(cat secrets/postgres_password)" > secrets/database_url
#   docker compose build && docker compose up -d
#   homogenizer example bar-swing > job.json
#   homogenizer submit job.json --server http://localhost:8080 --wait --out result.json
#   docker compose logs -f worker
#   docker compose down            # add -v to delete the database volume
#
# The password is in two secret files (mounted under /run/secrets/), never in
# a command line or an environment variable (`ps`, `docker inspect` show
# neither). More workers: `docker compose up -d --scale worker=4`, or
# `homogenizer worker` on any machine that reaches the database. Every
# process applies the migrations at start, under PostgreSQL's advisory lock,
# so the start order does not matter.

name: homogenizer

x-homogenizer: &homogenizer
  image: homogenizer:local
  restart: unless-stopped
  depends_on:
    postgres:
      condition: service_healthy
  secrets: [database_url]
  environment: &environment
    HOMOGENIZER_DATABASE_FILE: /run/secrets/database_url
    # the fine-model cache in the database, shared by every node (the
    # image's default is a directory under /data)
    HOMOGENIZER_CACHE: database
    HOMOGENIZER_LOG_JSON: "true"
    HOMOGENIZER_GRACE_PERIOD: "30"
  # longer than the grace period (30 s): at `docker compose stop` running jobs
  # finish, or are re-queued, before the container is killed
  stop_grace_period: 40s

services:
  postgres:
    image: postgres:16
    restart: unless-stopped
    secrets: [postgres_password]
    environment:
      POSTGRES_USER: homogenizer
      POSTGRES_PASSWORD_FILE: /run/secrets/postgres_password
      POSTGRES_DB: homogenizer
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U homogenizer -d homogenizer"]
      interval: 2s
      timeout: 3s
      retries: 30

  api:
    <<: *homogenizer
    # the one service that builds the image; `worker` runs the same tag
    build: .
    command: [serve, --role, api, --node-name, api]
    ports:
      - "8080:8080"
    # the image's HEALTHCHECK (curl /healthz on port 8080) applies

  worker:
    <<: *homogenizer
    pull_policy: never
    command: [worker, --workers, "1"]
    environment:
      <<: *environment
      # health and metrics (no job API), so the image's /healthz check applies
      HOMOGENIZER_METRICS_BIND: 0.0.0.0:8080
    deploy:
      replicas: 2

secrets:
  postgres_password:
    file: ./secrets/postgres_password
  database_url:
    file: ./secrets/database_url

volumes:
  pgdata:
