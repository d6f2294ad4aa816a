# The whole toolchain with its C and ARM tools: the same set-up as README.md (`make venv`).
#   docker build -t hipmoment-toolchain .
#   docker run --rm -v "$PWD/artifacts:/opt/toolchain/artifacts" hipmoment-toolchain
# constraints.txt pins torch==2.13.0, the CPU build: PyTorch's CPU index (the default below) serves it;
# point PIP_EXTRA_INDEX_URL at a mirror of that index if the build machine cannot reach it.
FROM python:3.11-slim-bookworm

ARG PIP_EXTRA_INDEX_URL="https://download.pytorch.org/whl/cpu"
ENV PIP_EXTRA_INDEX_URL=${PIP_EXTRA_INDEX_URL} \
    PIP_NO_CACHE_DIR=1 \
    PYTHONDONTWRITEBYTECODE=1

# gcc/make: host firmware library and the study trainer's native kernels; cmake: the exported library's CMakeLists.txt (its test);
# gcc-arm-none-eabi + newlib: Cortex-M4 image; qemu: runs it;
# valgrind: the inference node's instruction count (toolchain bench); rt-tests: cyclictest, the
# machine's wake-up floor in benchmarks/hil_latency.py.
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends \
        make gcc libc6-dev cmake gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm rt-tests valgrind \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/toolchain
COPY . .
RUN make venv PYTHON=python3

ENV PATH=/opt/toolchain/.venv/bin:${PATH}
ENTRYPOINT ["toolchain"]
CMD ["build-model", "--out", "/opt/toolchain/artifacts"]
