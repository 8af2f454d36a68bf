#!/usr/bin/env bash
# LeRobot 0.4 decodes video features with torchcodec, which loads the system's FFmpeg libraries.
# Adds both to the PyTorch peer's venv, so the test that has LeRobot read an mp4 export runs.
# usage: .ci/video-decoder.sh VENV
set -euo pipefail
venv="$1"
ffmpeg_libs='^lib(avcodec|avformat|avutil|avdevice|avfilter|swscale|swresample)[0-9]+$'
if ! ldconfig -p | grep -q 'libavdevice\.so\.'; then
  # The search also lists packages that provide a name (the -extra builds); keep exact names.
  find_libs() { apt-cache --names-only search "$ffmpeg_libs" | cut -d' ' -f1 | grep -E "$ffmpeg_libs" || true; }
  packages=$(find_libs)
  if [ -z "$packages" ]; then
    apt-get update -qq
    packages=$(find_libs)
  fi
  # shellcheck disable=SC2086 # one package a word
  apt-get install -y -qq --no-install-recommends $packages >/dev/null
fi
if ! "$venv/bin/python" -c 'import torchcodec.decoders' 2>/dev/null; then
  "$venv/bin/pip" install -q torchcodec==1.0.0
fi
echo "video decoder for LeRobot: torchcodec $("$venv/bin/python" -c 'import torchcodec; print(torchcodec.__version__)')"
