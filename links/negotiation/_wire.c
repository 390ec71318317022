/* links.negotiation._wire: the quantised payload's packing, unpacking and interpolation in C.
 *
 * The raw layer under links/negotiation/quantise.py and codec.py (as FMPy keeps the C API
 * in a layer of its own): each function does what the Python it replaced did, in the same
 * float64 operations in the same order, so a closed loop over a modem is the same to the bit.
 * It is built with -ffp-contract=off (setup.py): a fused multiply-add would round once where
 * Python rounds twice.
 *
 * Arrays come in as buffers of float64 or int64 (the Python layer makes them so) and are
 * checked for size; every index read from a table is checked before it is used.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <limits.h>
#include <string.h>

#define ANCHOR_BYTES 12

typedef struct {
    double p_range, p_quantum;
    int p_bits;
    double h_range, h_quantum;
    int h_bits;
} Layout;

static int parse_layout(PyObject *tuple, Layout *layout) {
    if (!PyArg_ParseTuple(tuple, "ddiddi", &layout->p_range, &layout->p_quantum, &layout->p_bits,
                          &layout->h_range, &layout->h_quantum, &layout->h_bits))
        return 0;
    if (layout->p_bits < 2 || layout->p_bits > 32 || layout->h_bits < 2 || layout->h_bits > 32) {
        PyErr_SetString(PyExc_ValueError, "quantised layout: field bits must be 2..32");
        return 0;
    }
    return 1;
}

/* OR the low `bits` bits of `value` into `out` at bit `offset`, least significant bit first. */
static void put_bits(uint8_t *out, uint64_t offset, uint64_t value, int bits) {
    while (bits > 0) {
        uint64_t byte = offset >> 3;
        int shift = (int)(offset & 7), take = 8 - shift;
        if (take > bits) take = bits;
        out[byte] |= (uint8_t)((value & ((1u << take) - 1)) << shift);
        value >>= take;
        offset += (uint64_t)take;
        bits -= take;
    }
}

static uint64_t get_bits(const uint8_t *in, uint64_t offset, int bits) {
    uint64_t value = 0;
    int done = 0;
    while (done < bits) {
        uint64_t byte = offset >> 3;
        int shift = (int)(offset & 7), take = 8 - shift;
        if (take > bits - done) take = bits - done;
        value |= (uint64_t)((in[byte] >> shift) & ((1u << take) - 1)) << done;
        offset += (uint64_t)take;
        done += take;
    }
    return value;
}

/* pack_quantised(eta, theta, knots, layout) -> bytes, or None when a value is outside its field.
 *
 * eta, theta: float64 (K, 3) C-contiguous; knots: int64 (M,) row indices into them; layout:
 * (position range, quantum, bits, heading range, quantum, bits). The payload: eta[knots[0]] as
 * float32 (the anchor), then every field of eta[knots[1:]] and theta[knots] less the anchor,
 * as level indices, back to back. */
static PyObject *pack_quantised(PyObject *self, PyObject *args) {
    Py_buffer eta, theta, knots;
    PyObject *layout_tuple, *result = NULL;
    Layout L;
    if (!PyArg_ParseTuple(args, "y*y*y*O", &eta, &theta, &knots, &layout_tuple)) return NULL;
    if (!parse_layout(layout_tuple, &L)) goto done;
    Py_ssize_t rows_in = eta.len / (Py_ssize_t)(3 * sizeof(double)), m = knots.len / (Py_ssize_t)sizeof(int64_t);
    if (eta.len != theta.len || eta.len % (Py_ssize_t)(3 * sizeof(double)) || m < 1) {
        PyErr_SetString(PyExc_ValueError, "pack_quantised: eta and theta must be float64 (K, 3) alike, knots non-empty");
        goto done;
    }
    const double *e = (const double *)eta.buf, *t = (const double *)theta.buf;
    const int64_t *k = (const int64_t *)knots.buf;
    for (Py_ssize_t i = 0; i < m; i++) {
        if (k[i] < 0 || k[i] >= rows_in) {
            PyErr_SetString(PyExc_IndexError, "pack_quantised: a knot index is outside the trajectory");
            goto done;
        }
    }
    int knot_bits = 2 * L.p_bits + L.h_bits;
    uint64_t total_bits = (uint64_t)(2 * m - 1) * (uint64_t)knot_bits;
    Py_ssize_t size = ANCHOR_BYTES + (Py_ssize_t)((total_bits + 7) / 8);
    result = PyBytes_FromStringAndSize(NULL, size);
    if (result == NULL) goto done;
    uint8_t *out = (uint8_t *)PyBytes_AS_STRING(result);
    memset(out, 0, (size_t)size);
    float anchor[3];
    double reference[3];
    for (int c = 0; c < 3; c++) {
        anchor[c] = (float)e[3 * k[0] + c];
        reference[c] = (double)anchor[c];
    }
    for (int c = 0; c < 3; c++) { /* float32, little endian */
        uint32_t bits;
        memcpy(&bits, &anchor[c], sizeof bits);
        for (int b = 0; b < 4; b++) out[4 * c + b] = (uint8_t)(bits >> (8 * b));
    }
    uint64_t offset = 0;
    for (Py_ssize_t row = 0; row < 2 * m - 1; row++) {
        const double *v = row < m - 1 ? e + 3 * k[row + 1] : t + 3 * k[row - (m - 1)];
        double n = v[0] - reference[0], east = v[1] - reference[1], h = v[2] - reference[2];
        if (!(-L.p_range <= n && n <= L.p_range && -L.p_range <= east && east <= L.p_range &&
              -L.h_range <= h && h <= L.h_range)) { /* (NaN: false) */
            Py_DECREF(result);
            result = Py_None;
            Py_INCREF(result);
            goto done;
        }
        /* nearbyint rounds half to even in the default rounding mode, as Python's round does */
        put_bits(out + ANCHOR_BYTES, offset, (uint64_t)nearbyint((n + L.p_range) / L.p_quantum), L.p_bits);
        put_bits(out + ANCHOR_BYTES, offset + (uint64_t)L.p_bits,
                 (uint64_t)nearbyint((east + L.p_range) / L.p_quantum), L.p_bits);
        put_bits(out + ANCHOR_BYTES, offset + 2 * (uint64_t)L.p_bits,
                 (uint64_t)nearbyint((h + L.h_range) / L.h_quantum), L.h_bits);
        offset += (uint64_t)knot_bits;
    }
done:
    PyBuffer_Release(&eta);
    PyBuffer_Release(&theta);
    PyBuffer_Release(&knots);
    return result;
}

/* unpack_quantised(payload, m, layout, out) -> 0, or 1 when padding bits after the last field are set.
 *
 * out: a writable float64 buffer of 2 * m * 3 values, filled as (2, m, 3): eta's sent knots, then
 * theta's; each field is level * quantum - range + the anchor's. The payload's size is the
 * caller's check (QuantisedLayout.decode_knots). */
static PyObject *unpack_quantised(PyObject *self, PyObject *args) {
    Py_buffer payload, out;
    Py_ssize_t m;
    PyObject *layout_tuple, *result = NULL;
    Layout L;
    if (!PyArg_ParseTuple(args, "y*nOw*", &payload, &m, &layout_tuple, &out)) return NULL;
    if (!parse_layout(layout_tuple, &L)) goto done;
    int knot_bits = 2 * L.p_bits + L.h_bits;
    uint64_t total_bits = m >= 1 && m <= 65535 ? (uint64_t)(2 * m - 1) * (uint64_t)knot_bits : 0;
    if (m < 1 || m > 65535 || payload.len != ANCHOR_BYTES + (Py_ssize_t)((total_bits + 7) / 8) ||
        out.len != (Py_ssize_t)(6 * m * sizeof(double))) {
        PyErr_SetString(PyExc_ValueError, "unpack_quantised: payload or output size does not match the layout");
        goto done;
    }
    const uint8_t *in = (const uint8_t *)payload.buf, *packed = in + ANCHOR_BYTES;
    Py_ssize_t packed_bytes = payload.len - ANCHOR_BYTES;
    int padding = (int)((uint64_t)packed_bytes * 8 - total_bits);
    if (padding > 0 && get_bits(packed, total_bits, padding) != 0) {
        result = PyLong_FromLong(1);
        goto done;
    }
    float anchor[3];
    for (int c = 0; c < 3; c++) { /* float32, little endian */
        uint32_t bits = 0;
        for (int b = 0; b < 4; b++) bits |= (uint32_t)in[4 * c + b] << (8 * b);
        memcpy(&anchor[c], &bits, sizeof bits);
    }
    double *v = (double *)out.buf;
    double a0 = (double)anchor[0], a1 = (double)anchor[1], a2 = (double)anchor[2];
    v[0] = a0;
    v[1] = a1;
    v[2] = a2;
    uint64_t offset = 0;
    for (Py_ssize_t row = 1; row < 2 * m; row++) {
        double *r = v + 3 * row;
        r[0] = (double)get_bits(packed, offset, L.p_bits) * L.p_quantum - L.p_range + a0;
        r[1] = (double)get_bits(packed, offset + (uint64_t)L.p_bits, L.p_bits) * L.p_quantum - L.p_range + a1;
        r[2] = (double)get_bits(packed, offset + 2 * (uint64_t)L.p_bits, L.h_bits) * L.h_quantum - L.h_range + a2;
        offset += (uint64_t)knot_bits;
    }
    result = PyLong_FromLong(0);
done:
    PyBuffer_Release(&payload);
    PyBuffer_Release(&out);
    return result;
}

/* interpolate_plan(sent, places, weights, sent_places, full, max_magnitude) -> 0, 1 or 2.
 *
 * What codec._Interpolation.full then codec._plan do, for float64: sent is (2, M, 3) flat;
 * places int64 (3, n): per value not sent, the flat places of fp[j] and fp[j + 1] in sent and
 * its place in full; weights float64 (2, n): its x - xp[j] and xp[j + 1] - xp[j]; sent_places
 * int64 (2 * M * 3): where each sent value goes in full ((2, K, 3) flat, written). Each value
 * not sent is (fp[j+1] - fp[j]) / span * offset + fp[j], numpy.interp's operations.
 * 1: a sent value is not finite (full untouched: numpy's NaN rules are the caller's);
 * 2: a value of full is beyond +-max_magnitude. */
static PyObject *interpolate_plan(PyObject *self, PyObject *args) {
    Py_buffer sent, places, weights, sent_places, full;
    double max_magnitude;
    PyObject *result = NULL;
    if (!PyArg_ParseTuple(args, "y*y*y*y*w*d", &sent, &places, &weights, &sent_places, &full, &max_magnitude))
        return NULL;
    Py_ssize_t ns = sent.len / (Py_ssize_t)sizeof(double), nf = full.len / (Py_ssize_t)sizeof(double);
    Py_ssize_t gaps = weights.len / (Py_ssize_t)(2 * sizeof(double));
    if (places.len != (Py_ssize_t)(3 * gaps * sizeof(int64_t)) || sent_places.len != (Py_ssize_t)(ns * sizeof(int64_t)) ||
        weights.len != (Py_ssize_t)(2 * gaps * sizeof(double)) || nf != ns + gaps) {
        PyErr_SetString(PyExc_ValueError, "interpolate_plan: the tables do not match the sent and full sizes");
        goto done;
    }
    const double *s = (const double *)sent.buf, *offset = (const double *)weights.buf, *span = offset + gaps;
    const int64_t *before = (const int64_t *)places.buf, *after = before + gaps, *gap = after + gaps;
    const int64_t *to = (const int64_t *)sent_places.buf;
    double *f = (double *)full.buf;
    for (Py_ssize_t i = 0; i < ns; i++) {
        if (!isfinite(s[i])) {
            result = PyLong_FromLong(1);
            goto done;
        }
    }
    for (Py_ssize_t i = 0; i < gaps; i++) {
        if (before[i] < 0 || before[i] >= ns || after[i] < 0 || after[i] >= ns || gap[i] < 0 || gap[i] >= nf) {
            PyErr_SetString(PyExc_IndexError, "interpolate_plan: a table's place is outside its array");
            goto done;
        }
        double b = s[before[i]];
        f[gap[i]] = (s[after[i]] - b) / span[i] * offset[i] + b;
    }
    for (Py_ssize_t i = 0; i < ns; i++) {
        if (to[i] < 0 || to[i] >= nf) {
            PyErr_SetString(PyExc_IndexError, "interpolate_plan: a sent value's place is outside the plan");
            goto done;
        }
        f[to[i]] = s[i];
    }
    int beyond = 0;
    for (Py_ssize_t i = 0; i < nf; i++) beyond |= !(fabs(f[i]) <= max_magnitude);
    result = PyLong_FromLong(beyond ? 2 : 0);
done:
    PyBuffer_Release(&sent);
    PyBuffer_Release(&places);
    PyBuffer_Release(&weights);
    PyBuffer_Release(&sent_places);
    PyBuffer_Release(&full);
    return result;
}

/* ------------------------------------------------------------------ MAVLink 2 frames */

#define MAVLINK2_MAGIC 0xFD
#define SIGNED_FLAG 0x01
#define HEADER_BYTES 10
#define FIELDS_BYTES 15 /* DMPC_TRAJECTORY_FRAGMENT's fields before its data (dmpc.xml, wire order) */
#define MAX_DATA_BYTES 240
#define LINK_AND_STAMP_BYTES 7

/* CRC-16/MCRF4XX, MAVLink's crc_accumulate (checksum.h), from `crc`. */
static uint16_t crc_accumulate(const uint8_t *data, Py_ssize_t length, uint16_t crc) {
    for (Py_ssize_t i = 0; i < length; i++) {
        uint8_t tmp = (uint8_t)(data[i] ^ (uint8_t)(crc & 0xff));
        tmp ^= (uint8_t)(tmp << 4);
        crc = (uint16_t)((crc >> 8) ^ ((uint16_t)tmp << 8) ^ ((uint16_t)tmp << 3) ^ (tmp >> 4));
    }
    return crc;
}

static int in_range(long long value, long long high, const char *what) {
    if (value < 0 || value > high) {
        PyErr_Format(PyExc_ValueError, "unsigned_frames: %s %lld is outside 0..%lld", what, value, high);
        return 0;
    }
    return 1;
}

static void put_le(uint8_t *out, unsigned long long value, int bytes) {
    for (int b = 0; b < bytes; b++) out[b] = (uint8_t)(value >> (8 * b));
}

/* One frame of `piece`: its fields, data (trailing zero bytes cut, one kept), header, CRC, link id, stamp. */
static PyObject *one_frame(const uint8_t fields[FIELDS_BYTES], const uint8_t *piece, Py_ssize_t piece_len,
                           const long long header[5], long long link_id, unsigned long long stamp) {
    uint8_t payload[FIELDS_BYTES + MAX_DATA_BYTES];
    memcpy(payload, fields, FIELDS_BYTES);
    if (piece_len > 0) memcpy(payload + FIELDS_BYTES, piece, (size_t)piece_len);
    Py_ssize_t length = FIELDS_BYTES + piece_len;
    while (length > 1 && payload[length - 1] == 0) length--; /* (MAVLink 2 truncation) */
    Py_ssize_t size = HEADER_BYTES + length + 2 + LINK_AND_STAMP_BYTES;
    PyObject *frame = PyBytes_FromStringAndSize(NULL, size);
    if (frame == NULL) return NULL;
    uint8_t *f = (uint8_t *)PyBytes_AS_STRING(frame);
    f[0] = MAVLINK2_MAGIC;
    f[1] = (uint8_t)length;
    f[2] = SIGNED_FLAG;
    f[3] = 0;
    f[4] = (uint8_t)header[0];
    f[5] = (uint8_t)header[1];
    f[6] = (uint8_t)header[2];
    put_le(f + 7, (unsigned long long)header[3], 3);
    memcpy(f + HEADER_BYTES, payload, (size_t)length);
    uint8_t crc_extra = (uint8_t)header[4];
    uint16_t crc = crc_accumulate(&crc_extra, 1, crc_accumulate(f + 1, HEADER_BYTES - 1 + length, 0xFFFF));
    uint8_t *tail = f + HEADER_BYTES + length;
    put_le(tail, crc, 2);
    tail[2] = (uint8_t)link_id;
    put_le(tail + 3, stamp, 6); /* (the low 48 bits, as pymavlink packs a Q and keeps 6 bytes) */
    return frame;
}

/* unsigned_frames(payload, chunk, fields, header, signing) -> list of bytes
 *
 * The DMPC_TRAJECTORY_FRAGMENT frames of one message, each up to its signature (what pymavlink's
 * MAVLink_message.pack makes of it, less the last 6 bytes, sha256(key + frame)[:6], the caller's:
 * OpenSSL's SHA-256 is faster than one written here). payload cut into pieces of `chunk` bytes (one
 * empty piece for an empty payload); fields: (step, message_seq, horizon_knots, vehicle_id, round,
 * encoding, encoding_param); header: (seq, system, component, message id, crc extra); signing:
 * (link id, timestamp). Frame i has sequence number seq + i (mod 256) and timestamp + i. */
static PyObject *unsigned_frames(PyObject *self, PyObject *args) {
    Py_buffer payload;
    Py_ssize_t chunk;
    long long fv[7], header[5], link_id, timestamp;
    if (!PyArg_ParseTuple(args, "y*n(LLLLLLL)(LLLLL)(LL)", &payload, &chunk, &fv[0], &fv[1], &fv[2], &fv[3], &fv[4],
                          &fv[5], &fv[6], &header[0], &header[1], &header[2], &header[3], &header[4], &link_id,
                          &timestamp))
        return NULL;
    PyObject *frames = NULL;
    Py_ssize_t count = payload.len == 0 ? 1 : (payload.len + chunk - 1) / (chunk > 0 ? chunk : 1);
    static const long long field_high[7] = {0xFFFFFFFFLL, 0xFFFF, 0xFFFF, 255, 255, 255, 255};
    static const char *field_name[7] = {"step", "message_seq", "horizon_knots", "vehicle_id", "round", "encoding",
                                        "encoding_param"};
    static const long long header_high[5] = {255, 255, 255, 0xFFFFFF, 255};
    static const char *header_name[5] = {"seq", "system", "component", "message id", "crc extra"};
    if (chunk < 1 || chunk > MAX_DATA_BYTES || count > 255) {
        PyErr_Format(PyExc_ValueError, "unsigned_frames: %zd-byte pieces of a %zd-byte payload are not 1..255 "
                     "fragments of 1..%d bytes", chunk, payload.len, MAX_DATA_BYTES);
        goto done;
    }
    for (int i = 0; i < 7; i++)
        if (!in_range(fv[i], field_high[i], field_name[i])) goto done;
    for (int i = 0; i < 5; i++)
        if (!in_range(header[i], header_high[i], header_name[i])) goto done;
    if (!in_range(link_id, 255, "link id") || !in_range(timestamp, LLONG_MAX - 256, "timestamp")) goto done;
    frames = PyList_New(count);
    if (frames == NULL) goto done;
    const uint8_t *data = (const uint8_t *)payload.buf;
    for (Py_ssize_t index = 0; index < count; index++) {
        Py_ssize_t start = index * chunk, piece_len = payload.len - start < chunk ? payload.len - start : chunk;
        uint8_t fields[FIELDS_BYTES];
        put_le(fields, (unsigned long long)fv[0], 4);
        put_le(fields + 4, (unsigned long long)fv[1], 2);
        put_le(fields + 6, (unsigned long long)fv[2], 2);
        fields[8] = (uint8_t)fv[3];
        fields[9] = (uint8_t)fv[4];
        fields[10] = (uint8_t)index;
        fields[11] = (uint8_t)count;
        fields[12] = (uint8_t)fv[5];
        fields[13] = (uint8_t)fv[6];
        fields[14] = (uint8_t)piece_len;
        long long frame_header[5] = {(header[0] + index) % 256, header[1], header[2], header[3], header[4]};
        PyObject *frame = one_frame(fields, data + start, piece_len, frame_header, link_id,
                                    (unsigned long long)(timestamp + index));
        if (frame == NULL) {
            Py_CLEAR(frames);
            goto done;
        }
        PyList_SET_ITEM(frames, index, frame);
    }
done:
    PyBuffer_Release(&payload);
    return frames;
}

static PyMethodDef methods[] = {
    {"pack_quantised", pack_quantised, METH_VARARGS, "pack_quantised(eta, theta, knots, layout) -> bytes | None"},
    {"unpack_quantised", unpack_quantised, METH_VARARGS, "unpack_quantised(payload, m, layout, out) -> 0 | 1"},
    {"interpolate_plan", interpolate_plan, METH_VARARGS,
     "interpolate_plan(sent, places, weights, sent_places, full, max_magnitude) -> 0 | 1 | 2"},
    {"unsigned_frames", unsigned_frames, METH_VARARGS,
     "unsigned_frames(payload, chunk, fields, header, signing) -> list of bytes (each frame less its signature)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "links.negotiation._wire",
                                    "The quantised payload's packing, unpacking and interpolation, and the negotiation's MAVLink 2 frames, in C.", -1, methods};

/* The layer's interface version: links/negotiation/native.py refuses a build of another one (a checkout
 * updated without `make setup`). Raise it with any change of a function's arguments or results. */
#define WIRE_VERSION 2

PyMODINIT_FUNC PyInit__wire(void) {
    PyObject *m = PyModule_Create(&module);
    if (m != NULL && PyModule_AddIntConstant(m, "VERSION", WIRE_VERSION) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
