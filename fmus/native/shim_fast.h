/* The direct path of the native loader shim (fmus/native): the calls of a step, made on
 * the FMU's Python object by the shim itself instead of by pythonfmu's C++ library.
 * Included once by the generated translation unit of shim_fmi2.c.in after
 * shim_common.h; see fmus/native/__init__.py ("Direct path") for the design and the
 * measurements behind it.
 *
 * What pythonfmu 0.7 does per call, and this code does too: take the GIL
 * (PyGILState_Ensure), call the slave's method with a list of value references (and a
 * list of values), convert the result, hand every message the Python side queued
 * (log_queue, pythonfmu's LogMsg objects) to the logger, release the GIL. What it does
 * not: build the method name, the argument tuple and the list of references anew at
 * every call, and look up the log queue through a method call. A list of references
 * already passed is passed again (the adapter recognizes a request it has seen by
 * comparing lists: the same list is the cheapest comparison).
 *
 * The Python C API is reached through dlsym (the shim does not link libpython); every
 * object pointer is a void pointer here. The functions used are those of the stable
 * ABI but PyObject_Vectorcall (exported from 3.9). */
#ifndef ODIN_SHIM_FAST_H
#define ODIN_SHIM_FAST_H

#include <math.h>
#include <stdint.h>

#include "shim_python.h"

/* The direct path is used unless ODIN_COSIM_SHIM_DIRECT=0 (every call through pythonfmu). */
static int shim_direct_enabled(void)
{
    const char *v = getenv("ODIN_COSIM_SHIM_DIRECT");
    return shim_py_resolve() && !(v && strcmp(v, "0") == 0);
}

/* sys attribute through which the adapter (odin_model/fmu_support, OdinSlave.__init__)
 * offers its object: {thread ident: list}; the slave constructed by this thread during
 * the inner instantiate appends itself to the list. */
#define SHIM_CLAIMS "_odin_cosim_claims"

/* Before the inner instantiate (or reset): a fresh claim list for this thread. Returns
 * it (new reference) or NULL. Takes and releases the GIL. */
static PyObj *shim_claim_open(void)
{
    if (!shim_direct_enabled()) return NULL;
    int g = shim_py.GILState_Ensure();
    PyObj *claims = shim_py.Sys_GetObject(SHIM_CLAIMS); /* borrowed */
    if (!claims) {
        PyObj *d = shim_py.Dict_New();
        if (d) {
            shim_py.Sys_SetObject(SHIM_CLAIMS, d);
            shim_py.DecRef(d);
        }
        claims = shim_py.Sys_GetObject(SHIM_CLAIMS);
    }
    PyObj *list = NULL, *key = NULL;
    if (claims && (key = shim_py.Long_FromUnsignedLong(shim_py.Thread_get_thread_ident())) &&
        (list = shim_py.List_New(0)) && shim_py.Dict_SetItem(claims, key, list) != 0) {
        shim_py.DecRef(list);
        list = NULL;
    }
    if (key) shim_py.DecRef(key);
    if (shim_py.Err_Occurred()) shim_py.Err_Clear();
    shim_py.GILState_Release(g);
    return list;
}

/* After it: the one object that claimed (new reference), or NULL (none, or several). */
static PyObj *shim_claim_close(PyObj *list)
{
    if (!list) return NULL;
    int g = shim_py.GILState_Ensure();
    PyObj *claims = shim_py.Sys_GetObject(SHIM_CLAIMS);
    PyObj *key = shim_py.Long_FromUnsignedLong(shim_py.Thread_get_thread_ident());
    if (claims && key) shim_py.Dict_DelItem(claims, key);
    if (key) shim_py.DecRef(key);
    PyObj *obj = NULL;
    if (shim_py.List_Size(list) == 1) {
        obj = shim_py.List_GetItem(list, 0);
        shim_py.IncRef(obj);
    }
    shim_py.DecRef(list);
    if (shim_py.Err_Occurred()) shim_py.Err_Clear();
    shim_py.GILState_Release(g);
    return obj;
}

/* Lists of value references passed before, per direction, reused while they match. */
#define SHIM_VR_CACHE 8
typedef struct {
    size_t n;
    unsigned int *vr;
    PyObj *list;
    PyObj **items;  /* the list's items as made (strong references): a list the Python side
                     * changed is not passed again */
} ShimVrList;

/* The native store: the slave's values in one array that the shim reads and writes
 * itself, so fmi2GetReal, fmi2SetReal and fmi2GetBoolean of a step do not enter Python.
 * Made by the adapter (odin_model/fmu_support/native.py, which mirrors this layout with
 * ctypes and owns the memory) when the shim offers it (shim_direct_attach): the slave
 * object, which the shim holds, keeps it alive. The adapter keeps every field current:
 * the state of its state machine, whether the outputs need refreshing (dirty: set here by
 * every SetReal, cleared by the adapter's refresh), whether a Get must go to Python
 * (blocked: outputs that would not be finite, whose error only Python can say). A call
 * this path cannot serve exactly as Python would (a reference of another kind, a state
 * that refuses it, a value that is not finite, outputs to refresh) goes to Python, which
 * logs what is wrong: the statuses and messages are Python's, always. */
#define ODIN_BLOCK_MAGIC 0x424E444Fu /* "ODNB" */
#define ODIN_BLOCK_VERSION 3u
#define ODIN_KIND_REAL 0
#define ODIN_KIND_BOOLEAN 2
typedef struct {
    uint32_t magic, version, size, pad0;
    int32_t state;          /* the adapter's state bit (odin_model/fmu_support/binding.py) */
    int32_t dirty;          /* outputs are stale: a Get goes to Python, which refreshes */
    int32_t configured;
    int32_t blocked;        /* every Get goes to Python (non-finite outputs to report) */
    int32_t readable;       /* the states in which a Get is allowed (bit mask) */
    int32_t settable;       /* the states in which a Set is allowed at all */
    int64_t input_version;  /* incremented by every Set that wrote a value */
    uint64_t n;             /* variables, by value reference 0 .. n-1 */
    double *values;         /* [n]: Reals, and the Boolean outputs as 0.0 / 1.0 */
    const uint8_t *kind;    /* [n]: 0 Real, 1 Integer, 2 Boolean, 3 String */
    const uint8_t *set_in;  /* [n]: the states (bit mask) in which it may be set */
    const uint8_t *served;  /* [n]: 1 if a Get of it may be answered from values */
    /* fmi2DoStep in C (shim_block_do_step), for an FMU whose step and outputs are native
     * kernels (odin_model/kernels/c/odin_store.c): */
    double next_time;       /* the end of the last step (the next currentCommunicationPoint) */
    double comm_rtol, comm_htol; /* its tolerance (odin_model/fmu_support/binding.py) */
    double step_h;          /* the step size the step function is prepared for; 0: any */
    int32_t step_state;     /* the state bit in which DoStep is allowed (StepComplete) */
    int32_t time_vr;        /* the Real holding the time (-1: none) */
    int32_t has_booleans;   /* the FMU has Boolean outputs (their Python copy goes stale) */
    int32_t booleans_stale; /* set here after the outputs were computed in C */
    int (*step)(void *args, double t, double h); /* NULL: every DoStep goes to Python */
    void *step_args;
    int (*outputs)(void *args);              /* 0: written; else Python refreshes */
    void *outputs_args;
} OdinBlock;

/* The Python side of one instance on the direct path. */
typedef struct {
    OdinBlock *block;                 /* the native store, or NULL (Python serves Get/Set) */
    PyObj *obj;                       /* the slave (strong reference) */
    PyObj *do_step, *get_real, *set_real, *get_integer, *get_boolean; /* bound methods */
    PyObj *refresh;                   /* _odin_native_refresh (after a C step), or NULL */
    PyObj *log_queue_name;            /* interned "log_queue" */
    ShimVrList get[SHIM_VR_CACHE], set[SHIM_VR_CACHE];
    size_t get_next, set_next;        /* slot replaced next when a cache is full */
    double last_successful_time;      /* fmi2LastSuccessfulTime (cppfmu's, for this path) */
} ShimDirect;

static void shim_vr_clear(ShimVrList *c)
{
    if (c->list) shim_py.DecRef(c->list);
    for (size_t i = 0; c->items && i < c->n; i++) shim_py.DecRef(c->items[i]);
    free(c->items);
    free(c->vr);
    c->vr = NULL;
    c->list = NULL;
    c->items = NULL;
    c->n = 0;
}

/* The cached list still holds exactly the items it was made with. */
static int shim_vr_intact(const ShimVrList *c)
{
    if (shim_py.List_Size(c->list) != (intptr_t)c->n) return 0;
    for (size_t i = 0; i < c->n; i++)
        if (shim_py.List_GetItem(c->list, (intptr_t)i) != c->items[i]) return 0;
    return 1;
}

/* Drop the Python side (with the GIL held). */
static void shim_direct_clear(ShimDirect *d)
{
    d->block = NULL; /* the slave owns it: it goes with the object */
    PyObj **refs[] = {&d->obj, &d->do_step, &d->get_real, &d->set_real, &d->get_integer,
                      &d->get_boolean, &d->refresh, &d->log_queue_name};
    for (size_t i = 0; i < sizeof refs / sizeof refs[0]; i++) {
        if (*refs[i]) shim_py.DecRef(*refs[i]);
        *refs[i] = NULL;
    }
    for (size_t i = 0; i < SHIM_VR_CACHE; i++) {
        shim_vr_clear(&d->get[i]);
        shim_vr_clear(&d->set[i]);
    }
}

static PyObj *shim_call(PyObj *method, PyObj *a, PyObj *b);

/* Offer the slave the native store: obj._odin_native_attach(version, path of this
 * library) returns the block's address (or 0: it keeps its values in Python). A block of
 * another layout is not used. With the GIL held. */
static OdinBlock *shim_direct_attach(PyObj *obj)
{
    PyObj *method = shim_py.Object_GetAttrString(obj, "_odin_native_attach");
    if (!method) {
        shim_py.Err_Clear();
        return NULL;
    }
    Dl_info info;
    const char *self = dladdr((void *)&shim_anchor, &info) && info.dli_fname ? info.dli_fname : "";
    PyObj *version = shim_py.Long_FromUnsignedLong(ODIN_BLOCK_VERSION);
    PyObj *path = shim_py.Unicode_FromString(self);
    PyObj *r = version && path ? shim_call(method, version, path) : NULL;
    OdinBlock *b = NULL;
    if (r) {
        unsigned long long address = shim_py.Long_AsUnsignedLongLong(r);
        if (!shim_py.Err_Occurred() && address) b = (OdinBlock *)(uintptr_t)address;
        shim_py.DecRef(r);
    }
    if (shim_py.Err_Occurred()) shim_py.Err_Clear();
    if (version) shim_py.DecRef(version);
    if (path) shim_py.DecRef(path);
    shim_py.DecRef(method);
    if (b && (b->magic != ODIN_BLOCK_MAGIC || b->version != ODIN_BLOCK_VERSION ||
              b->size != sizeof(OdinBlock) || !b->values || !b->kind || !b->set_in || !b->served))
        b = NULL;
    return b;
}

/* fmi2GetReal / fmi3GetFloat64 from the native store: 1 if served (values written). */
static int shim_block_get_real(const OdinBlock *b, const unsigned int *vr, size_t nvr, double *value)
{
    if (!b || b->blocked || !(b->state & b->readable) || (b->dirty && b->configured)) return 0;
    for (size_t i = 0; i < nvr; i++)
        if (vr[i] >= b->n || b->kind[vr[i]] != ODIN_KIND_REAL || !b->served[vr[i]]) return 0;
    for (size_t i = 0; i < nvr; i++) value[i] = b->values[vr[i]];
    return 1;
}

/* fmi2GetBoolean of Boolean outputs (as int values, fmi2True = 1): 1 if served. */
static int shim_block_get_boolean(const OdinBlock *b, const unsigned int *vr, size_t nvr, int *value)
{
    if (!b || b->blocked || !(b->state & b->readable) || (b->dirty && b->configured)) return 0;
    for (size_t i = 0; i < nvr; i++)
        if (vr[i] >= b->n || b->kind[vr[i]] != ODIN_KIND_BOOLEAN || !b->served[vr[i]]) return 0;
    for (size_t i = 0; i < nvr; i++) value[i] = b->values[vr[i]] != 0.0;
    return 1;
}

/* fmi2SetReal into the native store: all values, or (0) none and Python says why. */
static int shim_block_set_real(OdinBlock *b, const unsigned int *vr, size_t nvr, const double *value)
{
    if (!b || !(b->state & b->settable)) return 0;
    for (size_t i = 0; i < nvr; i++) {
        unsigned int v = vr[i];
        if (v >= b->n || b->kind[v] != ODIN_KIND_REAL || !(b->set_in[v] & b->state) ||
            !isfinite(value[i]))
            return 0;
    }
    for (size_t i = 0; i < nvr; i++) b->values[vr[i]] = value[i];
    b->dirty = 1;
    b->input_version++;
    return 1;
}

/* fmi2DoStep in C: the checks of the adapter's do_step (odin_model/fmu_support/lifecycle.py:
 * the state, a finite h > 0, t within the tolerance of the end of the previous step), then
 * the native step and the native outputs. Returns 1 if the step was made (the outputs: 1
 * written, or *refresh = 1: Python must compute them); 0 if nothing was done and Python
 * must make the call (it says why, or handles what this path does not: a step size the
 * step is not prepared for, a kernel's refusal: the kernels write nothing then). */
static int shim_block_do_step(OdinBlock *b, double t, double h, int *refresh)
{
    *refresh = 0;
    if (!b || !b->step || b->state != b->step_state || !(h > 0.0) || !isfinite(h) || !isfinite(t) ||
        (b->step_h != 0.0 && h != b->step_h))
        return 0;
    double at = fabs(t);
    double tol = b->comm_rtol * (at > 1.0 ? at : 1.0) + b->comm_htol * h;
    double gap = t - b->next_time;
    if (!(-tol <= gap && gap <= tol)) return 0;
    if (b->step(b->step_args, t, h) != 0) return 0;
    b->next_time = t + h;
    if (b->time_vr >= 0) b->values[b->time_vr] = t + h;
    if (b->outputs && b->outputs(b->outputs_args) == 0) {
        b->dirty = 0;
        b->blocked = 0;
        b->booleans_stale = b->has_booleans;
    } else {
        b->dirty = 1;
        *refresh = 1;
    }
    return 1;
}

/* Make the direct path of an instance from the claimed object (steals obj). 0 if the
 * object lacks a method (then obj is released and the instance uses pythonfmu). */
static int shim_direct_open(ShimDirect *d, PyObj *obj)
{
    memset(d, 0, sizeof *d);
    d->last_successful_time = NAN;
    if (!obj) return 0;
    int g = shim_py.GILState_Ensure();
    d->obj = obj;
    d->do_step = shim_py.Object_GetAttrString(obj, "do_step");
    d->get_real = shim_py.Object_GetAttrString(obj, "get_real");
    d->set_real = shim_py.Object_GetAttrString(obj, "set_real");
    d->get_integer = shim_py.Object_GetAttrString(obj, "get_integer");
    d->get_boolean = shim_py.Object_GetAttrString(obj, "get_boolean");
    d->log_queue_name = shim_py.Unicode_InternFromString("log_queue");
    int ok = d->do_step && d->get_real && d->set_real && d->get_integer && d->get_boolean &&
             d->log_queue_name;
    if (!ok) shim_direct_clear(d);
    if (ok) d->block = shim_direct_attach(obj);
    if (d->block) /* without it no DoStep in C (shim2_direct_do_step) */
        d->refresh = shim_py.Object_GetAttrString(obj, "_odin_native_refresh");
    if (shim_py.Err_Occurred()) shim_py.Err_Clear();
    shim_py.GILState_Release(g);
    return ok;
}

/* The list of the references vr[0..n) (borrowed from the cache), or NULL. */
static PyObj *shim_vr_list(ShimVrList *cache, size_t *next, const unsigned int *vr, size_t n)
{
    ShimVrList *slot = NULL;
    for (size_t i = 0; i < SHIM_VR_CACHE; i++) {
        ShimVrList *c = &cache[i];
        if (c->list && c->n == n && (n == 0 || memcmp(c->vr, vr, n * sizeof *vr) == 0)) {
            if (shim_vr_intact(c)) return c->list;
            slot = c; /* changed by the Python side: made anew in its place */
            break;
        }
    }
    PyObj *list = shim_py.List_New((intptr_t)n);
    if (!list) return NULL;
    unsigned int *copy = n ? (unsigned int *)malloc(n * sizeof *vr) : NULL;
    PyObj **items = n ? (PyObj **)calloc(n, sizeof *items) : NULL;
    if (n && (!copy || !items)) {
        free(copy);
        free(items);
        shim_py.DecRef(list);
        return NULL;
    }
    for (size_t i = 0; i < n; i++) {
        PyObj *x = shim_py.Long_FromUnsignedLong(vr[i]);
        if (!x) {
            for (size_t j = 0; j < i; j++) shim_py.DecRef(items[j]);
            free(copy);
            free(items);
            shim_py.DecRef(list);
            return NULL;
        }
        shim_py.IncRef(x);  /* one reference for the list (stolen), one for items */
        items[i] = x;
        shim_py.List_SetItem(list, (intptr_t)i, x); /* cannot fail: i < n, a new list */
    }
    if (!slot) {
        slot = &cache[*next];
        *next = (*next + 1) % SHIM_VR_CACHE;
    }
    shim_vr_clear(slot);
    if (n) memcpy(copy, vr, n * sizeof *vr);
    slot->vr = copy;
    slot->n = n;
    slot->list = list;
    slot->items = items;
    return list;
}

/* Call a bound method with 0, 1 or 2 arguments (a NULL a: none; a NULL b: one): a new
 * reference, or NULL with an error. */
static PyObj *shim_call(PyObj *method, PyObj *a, PyObj *b)
{
    PyObj *argv[3] = {NULL, a, b};
    size_t nargs = a ? (b ? 2 : 1) : 0;
    return shim_py.Object_Vectorcall(method, argv + 1, nargs | SHIM_VECTORCALL_OFFSET, NULL);
}

/* The text of the pending Python exception (cleared), into buf. */
static void shim_exception_text(char *buf, size_t n)
{
    PyObj *type = NULL, *value = NULL, *tb = NULL;
    shim_py.Err_Fetch(&type, &value, &tb);
    const char *text = NULL;
    PyObj *s = value ? shim_py.Object_Str(value) : NULL;
    if (s) text = shim_py.Unicode_AsUTF8(s);
    snprintf(buf, n, "%s", text ? text : "unknown error");
    if (s) shim_py.DecRef(s);
    if (type) shim_py.DecRef(type);
    if (value) shim_py.DecRef(value);
    if (tb) shim_py.DecRef(tb);
    if (shim_py.Err_Occurred()) shim_py.Err_Clear();
}

/* Hand the messages the slave queued to log(status, category, message) and empty the
 * queue, as pythonfmu's clearLogBuffer does (LogMsg: status, category, msg). */
typedef void (*ShimLogFn)(void *ctx, int status, const char *category, const char *message);

static void shim_drain_log(ShimDirect *d, ShimLogFn log, void *ctx)
{
    PyObj *queue = shim_py.Object_GetAttr(d->obj, d->log_queue_name);
    if (!queue) {
        shim_py.Err_Clear();
        return;
    }
    intptr_t n = shim_py.List_Size(queue);
    for (intptr_t i = 0; i < n; i++) {
        PyObj *m = shim_py.List_GetItem(queue, i);
        if (!m) continue;
        PyObj *status = shim_py.Object_GetAttrString(m, "status");
        PyObj *category = shim_py.Object_GetAttrString(m, "category");
        PyObj *msg = shim_py.Object_GetAttrString(m, "msg");
        long st = status ? shim_py.Long_AsLong(status) : 3;
        if (st < 0 || st > 4) st = 3; /* not an FMI status: logged as an error */
        const char *cat = category ? shim_py.Unicode_AsUTF8(category) : NULL;
        const char *text = msg ? shim_py.Unicode_AsUTF8(msg) : NULL;
        if (shim_py.Err_Occurred()) shim_py.Err_Clear();
        log(ctx, (int)st, cat ? cat : "logAll", text ? text : "(unreadable message)");
        if (status) shim_py.DecRef(status);
        if (category) shim_py.DecRef(category);
        if (msg) shim_py.DecRef(msg);
    }
    if (n > 0) shim_py.List_SetSlice(queue, 0, n, NULL);
    if (shim_py.Err_Occurred()) shim_py.Err_Clear();
    shim_py.DecRef(queue);
}

#endif /* ODIN_SHIM_FAST_H */
