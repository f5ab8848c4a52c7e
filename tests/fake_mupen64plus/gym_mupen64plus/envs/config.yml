# Replaced by the test fixture (which points MUPEN_CMD and INPUT_DRIVER_PATH at fakes).
PORT_NUMBER: 8082
FRAME_SKIP: 5
MUPEN_CMD: mupen64plus
INPUT_DRIVER_PATH: /usr/local/lib/mupen64plus/mupen64plus-input-bot.so
USE_XVFB: False
