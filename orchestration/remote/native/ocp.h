/* The proxy's side of the wire protocol: writing requests, reading replies, with every
 * length checked against the frame (orchestration/remote/protocol.py is the protocol's
 * definition; ocp_constants.h, generated from it, holds its numbers).
 *
 * A reader never reads outside [p, p + n); a malformed frame gives -1 and a message
 * saying which field and why, never a crash (tests/test_remote_native.py feeds random
 * and mutated frames to these functions under AddressSanitizer). */
#ifndef OCP_H
#define OCP_H

#include <stddef.h>
#include <stdint.h>

#include "ocp_constants.h"

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "the proxy copies Reals as little-endian IEEE 754 bytes: a big-endian port must swap them"
#endif

/* ------------------------------------------------------------------ writer */
typedef struct {
    unsigned char *p;
    size_t n, cap;
    int oom;                /* an allocation failed: the frame is unusable */
} ocp_wr;

void ocp_wr_free(ocp_wr *w);
void ocp_wr_u8(ocp_wr *w, unsigned v);
void ocp_wr_u16(ocp_wr *w, unsigned v);
void ocp_wr_u32(ocp_wr *w, uint32_t v);
void ocp_wr_f64(ocp_wr *w, double v);
void ocp_wr_raw(ocp_wr *w, const void *data, size_t n);
void ocp_wr_str(ocp_wr *w, const char *s);            /* NULL is written as "" */
void ocp_wr_blob(ocp_wr *w, const void *data, size_t n);
void ocp_wr_u32s(ocp_wr *w, const unsigned int *v, size_t n);
void ocp_wr_f64s(ocp_wr *w, const double *v, size_t n);
void ocp_wr_i32s(ocp_wr *w, const int *v, size_t n);
void ocp_wr_strs(ocp_wr *w, const char *const *v, size_t n);
void ocp_wr_patch_u32(ocp_wr *w, size_t at, uint32_t v);
void ocp_wr_patch_u16(ocp_wr *w, size_t at, unsigned v);

/* ------------------------------------------------------------------ reader */
typedef struct {
    const unsigned char *p;
    size_t n, i;
    char *err;              /* where a failure is described (errlen bytes) */
    size_t errlen;
} ocp_rd;

int ocp_rd_u8(ocp_rd *r, uint8_t *v, const char *what);
int ocp_rd_u16(ocp_rd *r, uint16_t *v, const char *what);
int ocp_rd_u32(ocp_rd *r, uint32_t *v, const char *what);
int ocp_rd_f64(ocp_rd *r, double *v, const char *what);
int ocp_rd_raw(ocp_rd *r, size_t n, const unsigned char **out, const char *what);
/* a protocol string, checked (ends with its only NUL): *s points into the frame */
int ocp_rd_str(ocp_rd *r, const char **s, const char *what);
/* an array's count, checked against the bytes left (elem bytes per element) */
int ocp_rd_count(ocp_rd *r, size_t elem, uint32_t *n, const char *what);

/* ------------------------------------------------------------------ replies */
#define OCP_ANY_COUNT 0xffffffffu

typedef struct {
    uint8_t op;             /* the call sent */
    uint32_t count;         /* the array count its result must have, or OCP_ANY_COUNT */
} ocp_expect;

typedef struct {
    uint8_t op, status;
    uint32_t n_msgs;
    size_t msgs_at;         /* offset of its first message in the body */
    size_t msgs_end;        /* offset just after its last message */
    uint32_t count;         /* array count (bytes: length) of its result */
    size_t data_at;         /* offset of the result's first element */
    uint32_t handle;        /* result kind u32 */
} ocp_result;

/* A RESULTS body against the n calls sent: 0 and *n_done, or -1 with the reason in
 * errbuf. Checks every rule of protocol.py: op echoed, status in range, only the last
 * executed call worse than Warning and a short batch ending with one, counts as
 * expected, strings well formed, nothing left over. */
int ocp_parse_results(const unsigned char *body, size_t len, const ocp_expect *ex, int n,
                      ocp_result *out, int *n_done, char *errbuf, size_t errlen);
/* The next message of a result already checked by ocp_parse_results. */
void ocp_msg_at(const unsigned char *body, size_t len, size_t *pos, uint8_t *status,
                const char **instance, const char **category, const char **message);
/* The next string of a strs result already checked. */
const char *ocp_str_at(const unsigned char *body, size_t len, size_t *pos);

typedef struct {
    uint16_t version;
    uint8_t auth;
    const unsigned char *nonce;   /* OCP_NONCE bytes if auth */
    uint8_t fmi_major;
    const char *guid, *model_identifier;
} ocp_hello;

/* HELLO, WELCOME and ERROR bodies (kind byte included): 0 or -1 with the reason. */
int ocp_parse_hello(const unsigned char *body, size_t len, ocp_hello *h, char *errbuf,
                    size_t errlen);
int ocp_parse_welcome(const unsigned char *body, size_t len, int auth,
                      const unsigned char **mac, char *errbuf, size_t errlen);
int ocp_parse_error(const unsigned char *body, size_t len, const char **text);

#endif
