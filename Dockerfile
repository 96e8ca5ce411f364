# One image with both binaries; docker-compose.yml runs it as server and as workers.
FROM rust:1-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --bins -p oga-server -p oga-worker

FROM debian:bookworm-slim
RUN useradd --system --home /var/lib/oga oga && mkdir -p /var/lib/oga && chown oga /var/lib/oga
COPY --from=build /src/target/release/oga-server /src/target/release/oga-worker /usr/local/bin/
USER oga
WORKDIR /var/lib/oga
EXPOSE 8080
CMD ["oga-server", "serve", "--bind", "0.0.0.0:8080", "--db", "/var/lib/oga/oga.db"]
