# The OGA server with its database on a volume, and a scalable pool of workers.
#   OGA_CLIENT_TOKEN=… OGA_WORKER_TOKEN=… docker compose up --scale worker=4
# Tokens are required: the server listens beyond loopback inside the network.
services:
  server:
    build: .
    image: oga:latest
    command: ["oga-server", "serve", "--bind", "0.0.0.0:8080", "--db", "/var/lib/oga/oga.db"]
    environment:
      OGA_CLIENT_TOKEN: ${OGA_CLIENT_TOKEN:?set OGA_CLIENT_TOKEN}
      OGA_WORKER_TOKEN: ${OGA_WORKER_TOKEN:?set OGA_WORKER_TOKEN}
    ports:
      - "8080:8080"
    volumes:
      - oga-data:/var/lib/oga
    stop_signal: SIGTERM
    restart: unless-stopped

  worker:
    image: oga:latest
    command: ["oga-worker", "join", "--server", "http://server:8080"]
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

volumes:
  oga-data:
