# The swarm image: one image for every service (uav, fusion, record, replay...).
FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY swarm ./swarm
COPY agents ./agents
COPY fusion ./fusion
COPY logs ./logs
RUN pip install --no-cache-dir .
ENV PYTHONUNBUFFERED=1
ENTRYPOINT ["swarm"]
