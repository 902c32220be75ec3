# The pug package in an image: `pug sim`, `pug agent`, `pug log` and `pug run` are its commands.
#
#   docker build -f docker/Dockerfile -t pug:local .                      (from the repository root)
#   docker build -f docker/Dockerfile --build-arg BASE=local/bookworm-python -t pug:local .
#
# BASE is any image with Python >= 3.11 and its venv module (python:3.11-slim, or a Debian bookworm
# made with debootstrap --include=python3,python3-venv).  Offline: put wheels of the dependencies in
# docker/wheels/ (see docker/README.md) and pass --build-arg PIP_ARGS="--no-index --find-links /wheels".
ARG BASE=python:3.11-slim
FROM ${BASE}

ARG PIP_ARGS=""
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PATH=/opt/pug/bin:$PATH

WORKDIR /src
COPY docker/wheels/ /wheels/
COPY pyproject.toml README.md ./
COPY schemas/ schemas/
COPY knowledge/ knowledge/
# pug_agent/data/knowledge is a symbolic link to ../../knowledge: copied as a link, it resolves here
COPY pug_agent/ pug_agent/
COPY pug_sim/ pug_sim/

# a virtual environment: Debian's Python refuses system-wide pip installs (PEP 668)
RUN python3 -m venv /opt/pug \
 && /opt/pug/bin/pip install --no-cache-dir ${PIP_ARGS} . \
 && rm -rf /src/build /wheels \
 && pug check /opt/pug/lib/python3*/site-packages/pug_agent/data/knowledge/robot2d

# unprivileged at run time; logs go to /logs (a volume in compose.yaml), the secured profile of
# compose.secure.yaml to /secure and its authority's key to /ca (volumes that take this ownership)
RUN useradd --create-home --uid 1000 pug && mkdir -p /logs /secure /ca && chown pug /logs /secure /ca \
 && chmod 700 /secure /ca
USER pug
WORKDIR /logs
ENTRYPOINT ["pug"]
CMD ["--help"]
