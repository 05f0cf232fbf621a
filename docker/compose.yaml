# Scale-out deployment: API + Celery workers + Redis (broker) + PostgreSQL (job store),
# uploads and artifacts on one volume that every node mounts.
#   HBIM_API_KEYS=alice:secret docker compose -f docker/compose.yaml up --scale worker=4
x-hbim-env: &hbim-env
  HBIM_QUEUE: celery
  HBIM_DATABASE_URL: postgresql://hbim:hbim@postgres:5432/hbim
  HBIM_BROKER_URL: redis://redis:6379/0
  HBIM_DATA_DIR: /data
  HBIM_JOB_TIMEOUT_S: "1800"
  HBIM_API_KEYS: ${HBIM_API_KEYS:?set HBIM_API_KEYS=name:secret,...}

services:
  api:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: hbim-symmetry:latest
    environment: *hbim-env
    ports:
      - "8000:8000"
    volumes:
      - shared:/data
    depends_on:
      - redis
      - postgres
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/v1/ready')"]
      interval: 10s
      retries: 5

  worker:
    image: hbim-symmetry:latest
    command: ["celery", "-A", "service.queue.celery_app", "worker", "--concurrency", "2", "--loglevel", "INFO"]
    environment: *hbim-env
    volumes:
      - shared:/data
    depends_on:
      - redis
      - postgres
      - api

  redis:
    image: redis:7
    command: ["redis-server", "--appendonly", "yes"]
    volumes:
      - redisdata:/data

  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: hbim
      POSTGRES_PASSWORD: hbim
      POSTGRES_DB: hbim
    volumes:
      - pgdata:/var/lib/postgresql/data

volumes:
  shared:
  redisdata:
  pgdata:
