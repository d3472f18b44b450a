#!/usr/bin/env python3
"""Serve a real 16-bit PGM (centi-kelvin) from Aravis's fake GigE Vision
camera on 127.0.0.1, for the client's bit-exactness test.

Uses libaravis-0.8 through ctypes: the GObject-introspection binding of
arv_fake_camera_set_fill_pattern frees the callback after the call
(scope="call") and the first frame segfaults. Runs until killed.
"""
import ctypes
import signal
import sys
import time

pgm_path = sys.argv[1]
data = open(pgm_path, "rb").read()
# Header: P5 <w> <h> <maxval> then one whitespace byte.
fields, i = [], 0
while len(fields) < 4:
    while data[i:i + 1].isspace():
        i += 1
    if data[i:i + 1] == b"#":
        while data[i:i + 1] != b"\n":
            i += 1
        continue
    j = i
    while not data[j:j + 1].isspace():
        j += 1
    fields.append(data[i:j])
    i = j
i += 1
assert fields[0] == b"P5", fields
w, h = int(fields[1]), int(fields[2])
raster = data[i:i + 2 * w * h]
# PGM is big-endian, the GigE Vision wire little-endian: swap once.
le = bytearray(len(raster))
le[0::2] = raster[1::2]
le[1::2] = raster[0::2]
frame = bytes(le)

lib = ctypes.CDLL("libaravis-0.8.so.0")
lib.arv_gv_fake_camera_new.restype = ctypes.c_void_p
lib.arv_gv_fake_camera_new.argtypes = [ctypes.c_char_p, ctypes.c_char_p]
lib.arv_gv_fake_camera_get_fake_camera.restype = ctypes.c_void_p
lib.arv_gv_fake_camera_get_fake_camera.argtypes = [ctypes.c_void_p]
lib.arv_buffer_get_data.restype = ctypes.c_void_p
lib.arv_buffer_get_data.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_size_t)]
FILL = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_uint32, ctypes.c_uint32, ctypes.c_uint32)
lib.arv_fake_camera_set_fill_pattern.argtypes = [ctypes.c_void_p, FILL, ctypes.c_void_p]


def fill(buffer, _data, _exposure, _gain, _pixel_format):
    size = ctypes.c_size_t(0)
    ptr = lib.arv_buffer_get_data(buffer, ctypes.byref(size))
    # size reports the received size (0); the buffer holds PayloadSize bytes,
    # which is Width·Height·2 once the client configured Mono16 at w×h.
    if ptr:
        ctypes.memmove(ptr, frame, len(frame))


callback = FILL(fill)  # kept alive for the process lifetime
gv = lib.arv_gv_fake_camera_new(b"127.0.0.1", b"GV01")
if not gv:
    sys.exit("cannot create the fake camera")
fake = lib.arv_gv_fake_camera_get_fake_camera(gv)
lib.arv_fake_camera_set_fill_pattern(fake, callback, None)
signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
while True:
    time.sleep(1)
