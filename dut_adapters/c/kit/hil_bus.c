/*
 * hil_bus.c -- the wire of the C DUT kit: E2E CRC, python-can's udp_multicast
 * datagrams (msgpack maps) and SocketCAN raw sockets.  docs/dut.md sections 2, 3 and 5
 * describe the bytes; this file is the C reading of them.
 *
 * udp_multicast, as python-can 4.x does it (can/interfaces/udp_multicast):
 *   socket(AF_INET6, SOCK_DGRAM); IPV6_MULTICAST_HOPS = 1; SO_REUSEADDR and
 *   SO_REUSEPORT = 1; SO_TIMESTAMPNS = 1; bind [::]:port; IPV6_JOIN_GROUP group on interface 0;
 *   (and, as the harness's hil_udp interface, IPV6_MULTICAST_ALL = 0 before bind: only the
 *   joined group is heard);
 *   one frame per datagram, a msgpack map of 11 keys; the receiver unpacks it
 *   and builds can.Message(check=True).  Multicast loopback is on, so every
 *   member -- the sender too -- receives each datagram: a node marks what it
 *   sends with its own "channel" string and drops datagrams carrying it.
 */
#define _DEFAULT_SOURCE
#define _POSIX_C_SOURCE 200809L

#include "hil_dut.h"
#include "hil_options.h"   /* generated: the environment variables' names (hil_shared/bus.py) */

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/select.h>
#include <sys/socket.h>

#if defined(__linux__)
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <sys/ioctl.h>
#define HIL_HAVE_SOCKETCAN 1
#endif

#define UDP_MAX_DATAGRAM 4096      /* python-can's max_buffer */
#define UDP_RCVBUF_BYTES (8 * 1024 * 1024)
/* Linux IPV6_MULTICAST_ALL (include/uapi/linux/in6.h); not every libc names it */
#ifdef IPV6_MULTICAST_ALL
#define HIL_IPV6_MULTICAST_ALL IPV6_MULTICAST_ALL
#else
#define HIL_IPV6_MULTICAST_ALL 29
#endif

/* ---------------------------------------------------------------------- */
/* E2E CRC */

static uint8_t crc_table[256];
static int crc_table_ready;

static void crc_make_table(void)
{
    for (int byte = 0; byte < 256; byte++) {
        uint8_t crc = (uint8_t)byte;
        for (int bit = 0; bit < 8; bit++)
            crc = (crc & 0x80u) ? (uint8_t)((crc << 1) ^ 0x1Du) : (uint8_t)(crc << 1);
        crc_table[byte] = crc;
    }
    crc_table_ready = 1;
}

uint8_t hil_crc8_sae_j1850(const uint8_t *data, size_t len)
{
    if (!crc_table_ready)
        crc_make_table();
    uint8_t crc = 0xFFu;
    for (size_t i = 0; i < len; i++)
        crc = crc_table[crc ^ data[i]];
    return (uint8_t)(crc ^ 0xFFu);
}

uint8_t hil_e2e_crc(uint16_t data_id, const uint8_t *data, size_t len)
{
    if (!crc_table_ready)
        crc_make_table();
    uint8_t crc = crc_table[0xFFu ^ (data_id & 0xFFu)];
    crc = crc_table[crc ^ ((data_id >> 8) & 0xFFu)];
    for (size_t i = 1; i < len; i++)
        crc = crc_table[crc ^ data[i]];
    return (uint8_t)(crc ^ 0xFFu);
}

/* ---------------------------------------------------------------------- */
/* msgpack: the subset python-can's datagrams use, written; any value, read */

typedef struct mp_out { uint8_t *p, *end; int overflow; } mp_out;

static void mp_raw(mp_out *o, const void *src, size_t n)
{
    if ((size_t)(o->end - o->p) < n) { o->overflow = 1; return; }
    memcpy(o->p, src, n);
    o->p += n;
}

static void mp_byte(mp_out *o, uint8_t b) { mp_raw(o, &b, 1); }

static void mp_be(mp_out *o, uint64_t v, int bytes)
{
    uint8_t buf[8];
    for (int i = 0; i < bytes; i++)
        buf[i] = (uint8_t)(v >> (8 * (bytes - 1 - i)));
    mp_raw(o, buf, (size_t)bytes);
}

static void mp_str(mp_out *o, const char *s)
{
    size_t n = strlen(s);
    if (n < 32) mp_byte(o, (uint8_t)(0xA0u | n));
    else if (n < 256) { mp_byte(o, 0xD9); mp_byte(o, (uint8_t)n); }
    else { mp_byte(o, 0xDA); mp_be(o, n, 2); }
    mp_raw(o, s, n);
}

static void mp_uint(mp_out *o, uint64_t v)  /* smallest encoding, as msgpack-python */
{
    if (v < 128) mp_byte(o, (uint8_t)v);
    else if (v < 256) { mp_byte(o, 0xCC); mp_byte(o, (uint8_t)v); }
    else if (v < 65536) { mp_byte(o, 0xCD); mp_be(o, v, 2); }
    else if (v <= 0xFFFFFFFFu) { mp_byte(o, 0xCE); mp_be(o, v, 4); }
    else { mp_byte(o, 0xCF); mp_be(o, v, 8); }
}

static void mp_bool(mp_out *o, int v) { mp_byte(o, v ? 0xC3 : 0xC2); }

static void mp_double(mp_out *o, double v)
{
    uint64_t bits;
    memcpy(&bits, &v, sizeof bits);
    mp_byte(o, 0xCB);
    mp_be(o, bits, 8);
}

size_t hil_udp_pack(const hil_frame *f, const char *tag, double timestamp, uint8_t *out, size_t out_len)
{
    mp_out o = { out, out + out_len, 0 };
    mp_byte(&o, 0x8B); /* fixmap, 11 pairs, in python-can's pack_message order */
    mp_str(&o, "timestamp");             mp_double(&o, timestamp);
    mp_str(&o, "arbitration_id");        mp_uint(&o, f->id);
    mp_str(&o, "is_extended_id");        mp_bool(&o, f->flags & HIL_FRAME_EXTENDED);
    mp_str(&o, "is_remote_frame");       mp_bool(&o, f->flags & HIL_FRAME_REMOTE);
    mp_str(&o, "is_error_frame");        mp_bool(&o, f->flags & HIL_FRAME_ERROR);
    mp_str(&o, "channel");               mp_str(&o, tag);
    mp_str(&o, "dlc");                   mp_uint(&o, f->len);
    mp_str(&o, "data");                  /* bytearray -> bin 8 (use_bin_type=True) */
    mp_byte(&o, 0xC4); mp_byte(&o, f->len); mp_raw(&o, f->data, f->len);
    mp_str(&o, "is_fd");                 mp_bool(&o, f->flags & HIL_FRAME_FD);
    mp_str(&o, "bitrate_switch");        mp_bool(&o, f->flags & HIL_FRAME_BRS);
    mp_str(&o, "error_state_indicator"); mp_bool(&o, f->flags & HIL_FRAME_ESI);
    return o.overflow ? 0 : (size_t)(o.p - out);
}

typedef enum { MP_NIL, MP_BOOL, MP_INT, MP_FLOAT, MP_STR, MP_BIN, MP_ARRAY, MP_MAP, MP_EXT } mp_type;

typedef struct mp_value {
    mp_type type;
    int negative;          /* MP_INT: value is i (else u) */
    uint64_t u;            /* MP_INT (non-negative), MP_BOOL, lengths of containers */
    int64_t i;
    double f;
    const uint8_t *ptr;    /* MP_STR, MP_BIN: bytes; MP_ARRAY: first element */
    size_t len;            /* MP_STR, MP_BIN: bytes; MP_ARRAY, MP_MAP: elements */
} mp_value;

typedef struct mp_in { const uint8_t *p, *end; } mp_in;

/* msgpack-python decodes str as strict UTF-8 (raw=False): anything else makes the datagram undecodable */
static int utf8_valid(const uint8_t *s, size_t n)
{
    size_t i = 0;
    while (i < n) {
        uint8_t c = s[i];
        size_t len = c < 0x80 ? 1 : (c & 0xE0) == 0xC0 ? 2 : (c & 0xF0) == 0xE0 ? 3 : (c & 0xF8) == 0xF0 ? 4 : 0;
        if (!len || i + len > n) return 0;
        uint32_t cp = len == 1 ? c : c & (0x7Fu >> len);
        for (size_t k = 1; k < len; k++) {
            if ((s[i + k] & 0xC0) != 0x80) return 0;
            cp = (cp << 6) | (s[i + k] & 0x3Fu);
        }
        if ((len == 2 && cp < 0x80) || (len == 3 && cp < 0x800) || (len == 4 && (cp < 0x10000 || cp > 0x10FFFF))
            || (cp >= 0xD800 && cp <= 0xDFFF))
            return 0;  /* overlong, out of range, surrogate */
        i += len;
    }
    return 1;
}

static int mp_take(mp_in *in, size_t n, const uint8_t **out)
{
    if ((size_t)(in->end - in->p) < n) return 0;
    *out = in->p;
    in->p += n;
    return 1;
}

static int mp_read_be(mp_in *in, int bytes, uint64_t *v)
{
    const uint8_t *b;
    if (!mp_take(in, (size_t)bytes, &b)) return 0;
    *v = 0;
    for (int i = 0; i < bytes; i++) *v = (*v << 8) | b[i];
    return 1;
}

static int mp_skip(mp_in *in, int depth);

/* One value; containers are not descended (their elements follow in the stream). */
static int mp_read(mp_in *in, mp_value *v)
{
    const uint8_t *b;
    uint64_t n;
    if (!mp_take(in, 1, &b)) return 0;
    uint8_t c = b[0];
    memset(v, 0, sizeof *v);
    if (c <= 0x7F) { v->type = MP_INT; v->u = c; return 1; }
    if (c >= 0xE0) { v->type = MP_INT; v->negative = 1; v->i = (int8_t)c; return 1; }
    if ((c & 0xF0) == 0x80) { v->type = MP_MAP; v->len = c & 0x0F; return 1; }
    if ((c & 0xF0) == 0x90) { v->type = MP_ARRAY; v->len = c & 0x0F; v->ptr = in->p; return 1; }
    if ((c & 0xE0) == 0xA0) {
        v->type = MP_STR; v->len = c & 0x1F;
        return mp_take(in, v->len, &v->ptr) && utf8_valid(v->ptr, v->len);
    }
    switch (c) {
    case 0xC0: v->type = MP_NIL; return 1;
    case 0xC2: case 0xC3: v->type = MP_BOOL; v->u = c == 0xC3; return 1;
    case 0xC4: case 0xC5: case 0xC6:
        if (!mp_read_be(in, 1 << (c - 0xC4), &n)) return 0;
        v->type = MP_BIN; v->len = (size_t)n; return mp_take(in, v->len, &v->ptr);
    case 0xD9: case 0xDA: case 0xDB:
        if (!mp_read_be(in, 1 << (c - 0xD9), &n)) return 0;
        v->type = MP_STR; v->len = (size_t)n;
        return mp_take(in, v->len, &v->ptr) && utf8_valid(v->ptr, v->len);
    case 0xCA: {
        uint32_t bits32; float f32;
        if (!mp_read_be(in, 4, &n)) return 0;
        bits32 = (uint32_t)n; memcpy(&f32, &bits32, 4);
        v->type = MP_FLOAT; v->f = f32; return 1; }
    case 0xCB:
        if (!mp_read_be(in, 8, &n)) return 0;
        v->type = MP_FLOAT; memcpy(&v->f, &n, 8); return 1;
    case 0xCC: case 0xCD: case 0xCE: case 0xCF:
        v->type = MP_INT; return mp_read_be(in, 1 << (c - 0xCC), &v->u);
    case 0xD0: case 0xD1: case 0xD2: case 0xD3: {
        int bytes = 1 << (c - 0xD0);
        if (!mp_read_be(in, bytes, &n)) return 0;
        int64_t s = bytes == 8 ? (int64_t)n : (int64_t)(n ^ (1ull << (8 * bytes - 1))) - (int64_t)(1ull << (8 * bytes - 1));
        v->type = MP_INT;
        if (s < 0) { v->negative = 1; v->i = s; } else v->u = (uint64_t)s;
        return 1; }
    case 0xDC: case 0xDD:
        if (!mp_read_be(in, c == 0xDC ? 2 : 4, &n)) return 0;
        v->type = MP_ARRAY; v->len = (size_t)n; v->ptr = in->p; return 1;
    case 0xDE: case 0xDF:
        if (!mp_read_be(in, c == 0xDE ? 2 : 4, &n)) return 0;
        v->type = MP_MAP; v->len = (size_t)n; return 1;
    case 0xD4: case 0xD5: case 0xD6: case 0xD7: case 0xD8:   /* fixext 1..16: an ExtType, truthy */
        v->type = MP_EXT; v->len = 1; return mp_take(in, 1 + ((size_t)1 << (c - 0xD4)), &v->ptr);
    case 0xC7: case 0xC8: case 0xC9:                         /* ext 8/16/32 */
        if (!mp_read_be(in, 1 << (c - 0xC7), &n)) return 0;
        v->type = MP_EXT; v->len = 1; return mp_take(in, (size_t)n + 1, &v->ptr);
    default:
        return 0; /* 0xC1: never used */
    }
}

static int mp_skip_children(mp_in *in, const mp_value *v, int depth)
{
    if (v->type == MP_ARRAY)
        for (size_t k = 0; k < v->len; k++) if (!mp_skip(in, depth + 1)) return 0;
    if (v->type == MP_MAP)
        for (size_t k = 0; k < 2 * v->len; k++) if (!mp_skip(in, depth + 1)) return 0;
    return 1;
}

static int mp_skip(mp_in *in, int depth)
{
    mp_value v;
    if (depth > 32 || !mp_read(in, &v)) return 0;
    return mp_skip_children(in, &v, depth);
}

/* Python truthiness of a value (python-can tests the flags with `if`). */
static int mp_truthy(const mp_value *v)
{
    switch (v->type) {
    case MP_NIL: return 0;
    case MP_BOOL: return v->u != 0;
    case MP_INT: return v->negative ? v->i != 0 : v->u != 0;
    case MP_FLOAT: return v->f != 0.0;
    default: return v->len != 0;
    }
}

static int key_is(const mp_value *k, const char *name)
{
    size_t n = strlen(name);
    return k->len == n && memcmp(k->ptr, name, n) == 0;
}

int hil_udp_unpack(const uint8_t *buf, size_t len, hil_frame *f, char *channel, size_t channel_len)
{
    mp_in in = { buf, buf + len };
    mp_value map, key, v;
    int have_dlc = 0, ext = 1, remote = 0, error = 0, fd = 0, brs = 0, esi = 0;  /* can.Message's defaults */
    uint64_t id = 0, dlc = 0;
    size_t data_len = 0;

    memset(f, 0, sizeof *f);
    if (channel && channel_len) channel[0] = '\0';
    if (!mp_read(&in, &map) || map.type != MP_MAP) return 0;
    for (size_t k = 0; k < map.len; k++) {
        if (!mp_read(&in, &key) || key.type != MP_STR) return 0;  /* keyword arguments are strings */
        if (!mp_read(&in, &v)) return 0;
        if (key_is(&key, "arbitration_id")) {
            if (v.type != MP_INT || v.negative) return 0;           /* None < 0 fails; "may not be negative" */
            id = v.u;
        } else if (key_is(&key, "dlc")) {
            if (v.type == MP_NIL) have_dlc = 0;
            else if (v.type != MP_INT || v.negative) return 0;      /* "DLC may not be negative" */
            else { dlc = v.u; have_dlc = 1; }
        } else if (key_is(&key, "data")) {
            if (v.type == MP_BIN) {
                if (v.len > sizeof f->data) return 0;
                memcpy(f->data, v.ptr, v.len); data_len = v.len;
            } else if (v.type == MP_ARRAY) {                        /* bytearray([ints]) works too */
                if (v.len > sizeof f->data) return 0;
                for (size_t j = 0; j < v.len; j++) {
                    mp_value e;
                    if (!mp_read(&in, &e) || e.type != MP_INT || e.negative || e.u > 255) return 0;
                    f->data[j] = (uint8_t)e.u;
                }
                data_len = v.len;
                continue;
            } else if (v.type == MP_NIL) {
                data_len = 0;
            } else {
                return 0;                                           /* bytearray(str) raises TypeError */
            }
        } else if (key_is(&key, "channel")) {
            if (v.type == MP_STR && channel && channel_len) {
                size_t n = v.len < channel_len - 1 ? v.len : channel_len - 1;
                memcpy(channel, v.ptr, n); channel[n] = '\0';
            }
        } else if (key_is(&key, "is_extended_id")) { ext = mp_truthy(&v);
        } else if (key_is(&key, "is_remote_frame")) { remote = mp_truthy(&v);
        } else if (key_is(&key, "is_error_frame")) { error = mp_truthy(&v);
        } else if (key_is(&key, "is_fd")) { fd = mp_truthy(&v);
        } else if (key_is(&key, "bitrate_switch")) { brs = mp_truthy(&v);
        } else if (key_is(&key, "error_state_indicator")) { esi = mp_truthy(&v);
        } else if (!key_is(&key, "timestamp") && !key_is(&key, "is_rx")) {
            return 0;                                               /* unexpected keyword argument */
        }
        if (!mp_skip_children(&in, &v, 0)) return 0;
    }
    if (in.p != in.end) return 0;                                   /* msgpack: ExtraData */
    /* can.Message(check=True)._check(), in its order */
    if (remote && (error || fd)) return 0;
    if (ext ? id >= 0x20000000u : id >= 0x800u) return 0;
    if (remote) data_len = 0;                                       /* a remote frame's data is dropped */
    if (!have_dlc) dlc = data_len;
    if (dlc > (fd ? 64u : 8u)) return 0;
    if (!remote && dlc != data_len) return 0;
    if (!fd && (brs || esi)) return 0;

    f->id = (uint32_t)id;
    f->len = (uint8_t)(remote ? (dlc > 8 ? 8 : dlc) : data_len);
    f->flags = (uint8_t)((ext ? HIL_FRAME_EXTENDED : 0) | (remote ? HIL_FRAME_REMOTE : 0) |
                         (error ? HIL_FRAME_ERROR : 0) | (fd ? HIL_FRAME_FD : 0) |
                         (brs ? HIL_FRAME_BRS : 0) | (esi ? HIL_FRAME_ESI : 0));
    return 1;
}

/* ---------------------------------------------------------------------- */
/* configuration */

static void set_err(char *err, size_t err_len, const char *fmt, const char *a, const char *b)
{
    if (err && err_len) snprintf(err, err_len, fmt, a, b);
}

/* "port" out of python-can's CAN_CONFIG JSON (a flat object of python-can keyword arguments) */
static long port_from_can_config(const char *json)
{
    const char *p = json ? strstr(json, "\"port\"") : NULL;
    if (!p) return 0;
    p += 6;
    while (*p == ' ' || *p == ':' || *p == '"') p++;
    return strtol(p, NULL, 10);
}

int hil_bus_config_from_env(hil_bus_config *c, char *err, size_t err_len)
{
    const char *interface = getenv(HIL_ENV_CAN_INTERFACE);
    const char *channel = getenv(HIL_ENV_CAN_CHANNEL);
    const char *port = getenv(HIL_ENV_CAN_PORT);
    const char *which_port = HIL_ENV_CAN_PORT;
    memset(c, 0, sizeof *c);
    c->hop_limit = 1;
    if (!interface || !*interface) interface = getenv(HIL_ENV_PYTHON_CAN_INTERFACE);
    if (!channel || !*channel) channel = getenv(HIL_ENV_PYTHON_CAN_CHANNEL);
    if (!interface || !*interface) interface = "udp_multicast";
    if (strcmp(interface, "udp_multicast") == 0) c->kind = HIL_BUS_UDP_MULTICAST;
    else if (strcmp(interface, "socketcan") == 0) c->kind = HIL_BUS_SOCKETCAN;
    else {
        set_err(err, err_len, HIL_ENV_CAN_INTERFACE " = %s: the C kit speaks udp_multicast and socketcan%s",
                interface, "");
        return -1;
    }
    if (!channel || !*channel) {
        set_err(err, err_len, "environment " HIL_ENV_CAN_CHANNEL " is not set: the DUT must be told the bus's %s%s",
                c->kind == HIL_BUS_UDP_MULTICAST ? "multicast group (the harness sets it; docs/dut.md)"
                                                 : "CAN device (vcan0, can0)", "");
        return -1;
    }
    if (strlen(channel) >= sizeof c->channel) {
        set_err(err, err_len, HIL_ENV_CAN_CHANNEL " = %s is too long%s", channel, "");
        return -1;
    }
    strcpy(c->channel, channel);
    if (c->kind == HIL_BUS_UDP_MULTICAST) {
        long value;
        char *end = NULL;
        if (port && *port) {
            value = strtol(port, &end, 10);
            if (*end) value = -1;
        } else {
            which_port = HIL_ENV_PYTHON_CAN_CONFIG " \"port\"";
            value = port_from_can_config(getenv(HIL_ENV_PYTHON_CAN_CONFIG));
            if (value == 0) {
                set_err(err, err_len, "environment " HIL_ENV_CAN_PORT " is not set: udp_multicast needs the run's "
                        "UDP port (the harness sets it; docs/dut.md)%s%s", "", "");
                return -1;
            }
        }
        if (value < 1 || value > 65535) {
            set_err(err, err_len, "%s = %s is not a UDP port (1..65535)", which_port, port ? port : "?");
            return -1;
        }
        c->port = (uint16_t)value;
    }
    return 0;
}

void hil_bus_describe(const hil_bus_config *c, char *out, size_t out_len)
{
    if (c->kind == HIL_BUS_UDP_MULTICAST)
        snprintf(out, out_len, "udp_multicast:%s:%u", c->channel, (unsigned)c->port);
    else
        snprintf(out, out_len, "socketcan:%s", c->channel);
}

/* ---------------------------------------------------------------------- */
/* open / send / receive */

static int open_udp(hil_bus *bus, char *err, size_t err_len)
{
    const hil_bus_config *c = &bus->config;
    struct sockaddr_in6 addr, *dest = (struct sockaddr_in6 *)(void *)bus->dest;
    struct ipv6_mreq mreq;
    int one = 1, hops = c->hop_limit, rcvbuf = UDP_RCVBUF_BYTES;
    char why[160];

    memset(&mreq, 0, sizeof mreq);
    if (inet_pton(AF_INET6, c->channel, &mreq.ipv6mr_multiaddr) != 1 || mreq.ipv6mr_multiaddr.s6_addr[0] != 0xFF) {
        set_err(err, err_len, "bus channel %s is not an IPv6 multicast group%s", c->channel, "");
        return -1;
    }
    if ((mreq.ipv6mr_multiaddr.s6_addr[1] & 0x0F) != 0x1) {
        set_err(err, err_len, "bus channel %s: udp_multicast needs an interface-local group (ff01::/16 or "
                "ff11::/16) so that frames never leave this host%s", c->channel, "");
        return -1;
    }
    mreq.ipv6mr_interface = 0;
    bus->fd = socket(AF_INET6, SOCK_DGRAM, 0);
    if (bus->fd < 0) goto fail;
    if (setsockopt(bus->fd, IPPROTO_IPV6, IPV6_MULTICAST_HOPS, &hops, sizeof hops) < 0) goto fail;
    if (setsockopt(bus->fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one) < 0) goto fail;
#ifdef SO_REUSEPORT
    if (setsockopt(bus->fd, SOL_SOCKET, SO_REUSEPORT, &one, sizeof one) < 0) goto fail;
#endif
#ifdef SO_TIMESTAMPNS
    /* as python-can (its receive timestamps); plain recv() never reads them */
    (void)setsockopt(bus->fd, SOL_SOCKET, SO_TIMESTAMPNS, &one, sizeof one);
#endif
    /* absorb bursts in the kernel, as hil_shared/udp_interface.py does (SO_RCVBUFFORCE needs CAP_NET_ADMIN) */
#ifdef SO_RCVBUFFORCE
    if (setsockopt(bus->fd, SOL_SOCKET, SO_RCVBUFFORCE, &rcvbuf, sizeof rcvbuf) < 0)
#endif
        (void)setsockopt(bus->fd, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof rcvbuf);
#ifdef __linux__
    /* hear only the group joined below (Linux >= 4.20; older kernels: isolation rests on the
       random port), as the harness's hil_udp interface does (hil_shared/udp_interface.py) */
    {
        int all = 0;
        (void)setsockopt(bus->fd, IPPROTO_IPV6, HIL_IPV6_MULTICAST_ALL, &all, sizeof all);
    }
#endif
    memset(&addr, 0, sizeof addr);
    addr.sin6_family = AF_INET6;
    addr.sin6_addr = in6addr_any;
    addr.sin6_port = htons(c->port);
    if (bind(bus->fd, (struct sockaddr *)&addr, sizeof addr) < 0) goto fail;
    if (setsockopt(bus->fd, IPPROTO_IPV6, IPV6_JOIN_GROUP, &mreq, sizeof mreq) < 0) goto fail;
    memset(dest, 0, sizeof *dest);
    dest->sin6_family = AF_INET6;
    dest->sin6_addr = mreq.ipv6mr_multiaddr;
    dest->sin6_port = htons(c->port);
    return 0;
fail:
    snprintf(why, sizeof why, "%s", strerror(errno));
    if (bus->fd >= 0) close(bus->fd);
    bus->fd = -1;
    set_err(err, err_len, "cannot open the udp_multicast socket: %s (group %s)", why, c->channel);
    return -1;
}

static int open_socketcan(hil_bus *bus, char *err, size_t err_len)
{
#ifdef HIL_HAVE_SOCKETCAN
    struct ifreq ifr;
    struct sockaddr_can addr;
    int one = 1;
    can_err_mask_t mask = CAN_ERR_MASK;
    char why[160];

    bus->fd = socket(PF_CAN, SOCK_RAW, CAN_RAW);
    if (bus->fd < 0) {
        snprintf(why, sizeof why, "%s", strerror(errno));
        set_err(err, err_len, "cannot open a SocketCAN socket: %s (this kernel may have no AF_CAN; "
                "docs/dut.md has the vcan set-up)%s", why, "");
        return -1;
    }
    memset(&ifr, 0, sizeof ifr);
    if (strlen(bus->config.channel) >= sizeof ifr.ifr_name) {
        close(bus->fd); bus->fd = -1;
        set_err(err, err_len, "SocketCAN device name %s is longer than %s characters", bus->config.channel, "15");
        return -1;
    }
    memcpy(ifr.ifr_name, bus->config.channel, strlen(bus->config.channel) + 1);
    if (ioctl(bus->fd, SIOCGIFINDEX, &ifr) < 0) {
        snprintf(why, sizeof why, "%s", strerror(errno));
        close(bus->fd); bus->fd = -1;
        set_err(err, err_len, "SocketCAN device %s: %s", bus->config.channel, why);
        return -1;
    }
    /* as python-can's socketcan bus: loopback on (other sockets hear us), own messages off,
       FD frames and error frames received (the runtime counts them) */
    (void)setsockopt(bus->fd, SOL_CAN_RAW, CAN_RAW_LOOPBACK, &one, sizeof one);
    (void)setsockopt(bus->fd, SOL_CAN_RAW, CAN_RAW_FD_FRAMES, &one, sizeof one);
    (void)setsockopt(bus->fd, SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &mask, sizeof mask);
    memset(&addr, 0, sizeof addr);
    addr.can_family = AF_CAN;
    addr.can_ifindex = ifr.ifr_ifindex;
    if (bind(bus->fd, (struct sockaddr *)&addr, sizeof addr) < 0) {
        snprintf(why, sizeof why, "%s", strerror(errno));
        close(bus->fd); bus->fd = -1;
        set_err(err, err_len, "cannot bind to SocketCAN device %s: %s", bus->config.channel, why);
        return -1;
    }
    return 0;
#else
    (void)bus;
    set_err(err, err_len, "SocketCAN needs Linux%s%s", "", "");
    return -1;
#endif
}

int hil_bus_open(hil_bus *bus, const hil_bus_config *config, const char *node, char *err, size_t err_len)
{
    struct timespec ts;
    memset(bus, 0, sizeof *bus);
    bus->config = *config;
    bus->fd = -1;
    clock_gettime(CLOCK_REALTIME, &ts);
    snprintf(bus->tag, sizeof bus->tag, "%s-%ld-%06lx", node ? node : "dut", (long)getpid(),
             (unsigned long)(((uint64_t)ts.tv_nsec * 2654435761u) ^ (uint64_t)ts.tv_sec) & 0xFFFFFFul);
    if (config->kind == HIL_BUS_UDP_MULTICAST) return open_udp(bus, err, err_len);
    if (config->kind == HIL_BUS_SOCKETCAN) return open_socketcan(bus, err, err_len);
    set_err(err, err_len, "unknown bus kind%s%s", "", "");
    return -1;
}

int hil_bus_send(hil_bus *bus, const hil_frame *f)
{
    if (bus->fd < 0) { bus->send_errors++; return -1; }
    if (bus->config.kind == HIL_BUS_UDP_MULTICAST) {
        uint8_t buf[256];
        struct timespec ts;
        clock_gettime(CLOCK_REALTIME, &ts);
        size_t n = hil_udp_pack(f, bus->tag, (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec, buf, sizeof buf);
        ssize_t sent = n ? sendto(bus->fd, buf, n, 0, (const struct sockaddr *)(const void *)bus->dest,
                                  sizeof(struct sockaddr_in6)) : -1;
        if (sent < 0 || (size_t)sent < n) { bus->send_errors++; return -1; }
        return 0;
    }
#ifdef HIL_HAVE_SOCKETCAN
    {
        struct canfd_frame cf;
        size_t mtu = (f->flags & HIL_FRAME_FD) ? CANFD_MTU : CAN_MTU;
        memset(&cf, 0, sizeof cf);
        cf.can_id = f->id | ((f->flags & HIL_FRAME_EXTENDED) ? CAN_EFF_FLAG : 0) |
                    ((f->flags & HIL_FRAME_REMOTE) ? CAN_RTR_FLAG : 0);
        cf.len = f->len;
        memcpy(cf.data, f->data, f->len);
        ssize_t sent = write(bus->fd, &cf, mtu);
        if (sent < 0 || (size_t)sent != mtu) { bus->send_errors++; return -1; }
        return 0;
    }
#else
    bus->send_errors++;
    return -1;
#endif
}

int hil_bus_recv(hil_bus *bus, hil_frame *f)
{
    if (bus->fd < 0) return 0;
    if (bus->config.kind == HIL_BUS_UDP_MULTICAST) {
        uint8_t buf[UDP_MAX_DATAGRAM];
        char channel[64];
        for (;;) {
            ssize_t n = recv(bus->fd, buf, sizeof buf, MSG_DONTWAIT);
            if (n < 0) return 0;  /* EAGAIN: nothing waiting (EINTR: try again next pass) */
            if (!hil_udp_unpack(buf, (size_t)n, f, channel, sizeof channel)) { bus->undecodable++; continue; }
            if (strcmp(channel, bus->tag) == 0) { bus->own_echo++; continue; }
            return 1;
        }
    }
#ifdef HIL_HAVE_SOCKETCAN
    {
        struct canfd_frame cf;
        ssize_t n = recv(bus->fd, &cf, sizeof cf, MSG_DONTWAIT);
        if (n < 0) return 0;
        if (n != CAN_MTU && n != CANFD_MTU) { bus->undecodable++; return hil_bus_recv(bus, f); }
        memset(f, 0, sizeof *f);
        f->flags = (uint8_t)(((cf.can_id & CAN_EFF_FLAG) ? HIL_FRAME_EXTENDED : 0) |
                             ((cf.can_id & CAN_RTR_FLAG) ? HIL_FRAME_REMOTE : 0) |
                             ((cf.can_id & CAN_ERR_FLAG) ? HIL_FRAME_ERROR : 0) |
                             (n == CANFD_MTU ? HIL_FRAME_FD : 0) |
                             (n == CANFD_MTU && (cf.flags & CANFD_BRS) ? HIL_FRAME_BRS : 0) |
                             (n == CANFD_MTU && (cf.flags & CANFD_ESI) ? HIL_FRAME_ESI : 0));
        f->id = cf.can_id & ((cf.can_id & CAN_EFF_FLAG) ? CAN_EFF_MASK : CAN_SFF_MASK);
        f->len = cf.len > 64 ? 64 : cf.len;
        memcpy(f->data, cf.data, f->len);
        return 1;
    }
#else
    return 0;
#endif
}

int hil_bus_wait(hil_bus *bus, double timeout_s)
{
    fd_set set;
    struct timeval tv;
    if (bus->fd < 0) return 1;
    if (timeout_s < 0.0) timeout_s = 0.0;
    FD_ZERO(&set);
    FD_SET(bus->fd, &set);
    tv.tv_sec = (time_t)timeout_s;
    tv.tv_usec = (suseconds_t)((timeout_s - (double)tv.tv_sec) * 1e6);
    int n = select(bus->fd + 1, &set, NULL, NULL, &tv);
    return n != 0;  /* an error (EINTR) counts as "may be readable": the caller drains and re-checks */
}

void hil_bus_close(hil_bus *bus)
{
    if (bus->fd >= 0) close(bus->fd);
    bus->fd = -1;
}
