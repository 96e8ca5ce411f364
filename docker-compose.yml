# The OGA server with its database on a volume, and a scalable pool of workers.
#   OGA_CLIENT_TOKEN=… OGA_WORKER_TOKEN=… docker compose up --scale worker=4
# Tokens are required: the server listens beyond loopback inside the network.
#
# The `postgres` profile puts the queue in PostgreSQL, served by two servers (8080 and 8081)
# that share it, with every worker joined to both:
#   export OGA_PG_PASSWORD=… OGA_DB=postgres://oga:$OGA_PG_PASSWORD@postgres:5432/oga
#   export OGA_SERVERS=http://server:8080,http://server-2:8080
#   docker compose --profile postgres up --scale worker=4
services:
  server:
    build: .
    image: oga:latest
    command: ["oga-server", "serve", "--bind", "0.0.0.0:8080", "--db", "${OGA_DB:-/var/lib/oga/oga.db}"]
    environment: &server-env
      OGA_CLIENT_TOKEN: ${OGA_CLIENT_TOKEN:?set OGA_CLIENT_TOKEN}
      OGA_WORKER_TOKEN: ${OGA_WORKER_TOKEN:?set OGA_WORKER_TOKEN}
      OGA_DB_POOL: ${OGA_DB_POOL:-16}
    ports:
      - "8080:8080"
    volumes:
      - oga-data:/var/lib/oga
    stop_signal: SIGTERM
    restart: unless-stopped

  worker:
    image: oga:latest
    command: ["oga-worker", "join", "--server", "${OGA_SERVERS:-http://server:8080}"]
    environment:
      OGA_WORKER_TOKEN: ${OGA_WORKER_TOKEN:?set OGA_WORKER_TOKEN}
    depends_on:
      - server
    deploy:
      replicas: 2
    # SIGTERM makes a worker checkpoint and hand its lease back.
    stop_signal: SIGTERM
    stop_grace_period: 30s
    restart: unless-stopped

  # Profile `postgres`: the database, and a second server on it.
  postgres:
    image: postgres:15
    profiles: ["postgres"]
    environment:
      POSTGRES_USER: oga
      POSTGRES_PASSWORD: ${OGA_PG_PASSWORD:?set OGA_PG_PASSWORD}
      POSTGRES_DB: oga
    command: ["postgres", "-c", "max_connections=200"]
    volumes:
      - oga-pg:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "oga", "-d", "oga"]
      interval: 2s
      retries: 30
    restart: unless-stopped

  server-2:
    image: oga:latest
    profiles: ["postgres"]
    command: ["oga-server", "serve", "--bind", "0.0.0.0:8080", "--db", "${OGA_DB:?set OGA_DB to the postgres URL}"]
    environment: *server-env
    ports:
      - "8081:8080"
    depends_on:
      postgres:
        condition: service_healthy
    stop_signal: SIGTERM
    restart: unless-stopped

volumes:
  oga-data:
  oga-pg:
