# Several nodes of the job service on one PostgreSQL database
# (README.md, "Scale-out"). Untested: the dev machine has no Docker engine; the
# file is checked as YAML only.
#
#   docker compose up --build -d
#   homogenizer example bar-swing > job.json
#   homogenizer submit job.json --server http://localhost:8080 --wait --out result.json
#   docker compose logs -f worker1 worker2
#   docker compose down            # add -v to delete the database volume
#
# More workers: copy a worker service under another name (or run
# `homogenizer worker --database postgres://...` on any machine that reaches
# the database). Every process applies the migrations at start, under
# PostgreSQL's advisory lock, so the start order does not matter.

x-homogenizer: &homogenizer
  build: .
  restart: unless-stopped
  depends_on:
    postgres:
      condition: service_healthy
  environment:
    # the fine-model cache in the database, shared by every node (the
    # image's default is a directory under /data)
    HOMOGENIZER_CACHE: database
    HOMOGENIZER_LOG_JSON: "true"
  # longer than --grace-period (30 s): at `docker compose stop` running jobs
  # finish, or are re-queued, before the container is killed
  stop_grace_period: 40s

services:
  postgres:
    image: postgres:16
    restart: unless-stopped
    environment:
      POSTGRES_USER: homogenizer
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-homogenizer}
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
    command:
      - serve
      - --role
      - api
      - --bind
      - 0.0.0.0:8080
      - --database
      - postgres://homogenizer:${POSTGRES_PASSWORD:-homogenizer}@postgres:5432/homogenizer
      - --node-name
      - api
    ports:
      - "8080:8080"
    # the image's HEALTHCHECK (curl /healthz on port 8080) applies

  worker1:
    <<: *homogenizer
    command:
      - worker
      - --database
      - postgres://homogenizer:${POSTGRES_PASSWORD:-homogenizer}@postgres:5432/homogenizer
      - --node-name
      - worker1
      - --workers
      - "1"
      # health and metrics (no job API): the image's /healthz check applies
      - --metrics-bind
      - 0.0.0.0:8080

  worker2:
    <<: *homogenizer
    command:
      - worker
      - --database
      - postgres://homogenizer:${POSTGRES_PASSWORD:-homogenizer}@postgres:5432/homogenizer
      - --node-name
      - worker2
      - --workers
      - "1"
      - --metrics-bind
      - 0.0.0.0:8080

volumes:
  pgdata:
