# One image for every stare service; compose.yaml picks the service by command.
FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY stare ./stare
COPY schemas ./schemas
COPY services ./services
COPY pipelines ./pipelines
RUN pip install --no-cache-dir .
# Recordings (annotation clips) are mounted at /app/recordings, not baked in.
CMD ["stare", "--help"]
