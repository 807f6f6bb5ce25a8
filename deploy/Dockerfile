# Image for deploy/k8s: the release hire-bench binary, the configs and the deploy scripts.
#   docker build -f deploy/Dockerfile --build-arg GIT_COMMIT=$(git rev-parse HEAD) -t hire-bench .
FROM rust:1-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release -p hire-bench

FROM debian:bookworm-slim
ARG GIT_COMMIT=unknown
# No .git in the image: reports take the commit from here.
ENV HIRE_GIT_COMMIT=${GIT_COMMIT}
WORKDIR /opt/hire
COPY --from=build /src/target/release/hire-bench /usr/local/bin/hire-bench
COPY configs configs
COPY deploy deploy
