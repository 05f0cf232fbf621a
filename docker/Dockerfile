# The HBIM Symmetry service image: the API (hbim-symmetry serve) and the Celery worker
# (celery -A service.queue.celery_app worker) run from it. Build from the repository root:
#   docker build -f docker/Dockerfile -t hbim-symmetry .
FROM python:3.11-slim

# libraries the wheels load at run time: open3d (libusb, GL/EGL, gomp, X11, udev), usd-core;
# chromium and a font print datasheet.pdf (without them the datasheet is HTML and SVG only)
RUN apt-get update \
 && apt-get install -y --no-install-recommends libusb-1.0-0 libgl1 libegl1 libgomp1 libx11-6 libudev1 \
    chromium fonts-dejavu-core \
 && rm -rf /var/lib/apt/lists/*

WORKDIR /app
COPY requirements.txt ./
RUN pip install --no-cache-dir -r requirements.txt
COPY pyproject.toml README.md ./
COPY analysis ./analysis
COPY service ./service
COPY ifc_templates ./ifc_templates
RUN pip install --no-cache-dir --no-deps .
# numba's compiled kernels, cached at build time where the service's user may read and update
# them (site-packages is not writable by that user, and without a writable cache numba refuses)
ENV NUMBA_CACHE_DIR=/app/.numba-cache
RUN python -m analysis.warm && chown -R 1000:1000 /app/.numba-cache

ENV HBIM_DATA_DIR=/data
RUN mkdir -p /data && chown 1000:1000 /data
VOLUME /data
EXPOSE 8000
USER 1000:1000
CMD ["hbim-symmetry", "serve", "--host", "0.0.0.0", "--port", "8000"]
