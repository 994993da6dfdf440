/* Python's C API as the loader shim (fmus/native) reaches it: through dlsym, since the shim
 * does not link libpython, every object pointer a void pointer. Included by shim_fast.h
 * (the direct path of FMI 2.0) and by the FMI 3.0 shim; the checks of instantiation
 * (shim_checks.h) and of FMU states use it too. The functions are those of the stable
 * ABI but PyObject_Vectorcall (exported from 3.9). Their names are assembled at run time
 * ("Py" + name): the shim's file names none of the C API, which is how fmus/native tells
 * it from pythonfmu's library. */
#ifndef ODIN_SHIM_PYTHON_H
#define ODIN_SHIM_PYTHON_H

#include <stdint.h>

typedef void PyObj;

/* The C API functions the shim calls (resolved once; unresolved: the shim leaves Python to
 * pythonfmu). */
typedef struct {
    int (*GILState_Ensure)(void);
    void (*GILState_Release)(int);
    void (*IncRef)(PyObj *);
    void (*DecRef)(PyObj *);
    PyObj *(*List_New)(intptr_t);
    int (*List_SetItem)(PyObj *, intptr_t, PyObj *);
    PyObj *(*List_GetItem)(PyObj *, intptr_t);
    intptr_t (*List_Size)(PyObj *);
    int (*List_SetSlice)(PyObj *, intptr_t, intptr_t, PyObj *);
    int (*List_Append)(PyObj *, PyObj *);
    PyObj *(*Long_FromUnsignedLong)(unsigned long);
    unsigned long long (*Long_AsUnsignedLongLong)(PyObj *);
    PyObj *(*Unicode_FromString)(const char *);
    long (*Long_AsLong)(PyObj *);
    PyObj *(*Float_FromDouble)(double);
    double (*Float_AsDouble)(PyObj *);
    PyObj *(*Object_GetAttrString)(PyObj *, const char *);
    PyObj *(*Object_GetAttr)(PyObj *, PyObj *);
    int (*Object_IsTrue)(PyObj *);
    PyObj *(*Object_Str)(PyObj *);
    PyObj *(*Object_Vectorcall)(PyObj *, PyObj *const *, size_t, PyObj *);
    const char *(*Unicode_AsUTF8)(PyObj *);
    PyObj *(*Unicode_InternFromString)(const char *);
    PyObj *(*Err_Occurred)(void);
    void (*Err_Fetch)(PyObj **, PyObj **, PyObj **);
    void (*Err_Clear)(void);
    PyObj *(*Sys_GetObject)(const char *);
    int (*Sys_SetObject)(const char *, PyObj *);
    PyObj *(*Dict_New)(void);
    int (*Dict_SetItem)(PyObj *, PyObj *, PyObj *);
    PyObj *(*Dict_GetItem)(PyObj *, PyObj *);
    int (*Dict_DelItem)(PyObj *, PyObj *);
    unsigned long (*Thread_get_thread_ident)(void);
    PyObj *(*Import_ImportModule)(const char *);
    int (*List_Insert)(PyObj *, intptr_t, PyObj *);
    PyObj *(*Unicode_DecodeFSDefault)(const char *);
    void (*Err_NormalizeException)(PyObj **, PyObj **, PyObj **);
    PyObj *(*Dict_GetItemString)(PyObj *, const char *);
} ShimPy;

static ShimPy shim_py;
static int shim_py_state = 0; /* 0 not tried, 1 ready, -1 unavailable */

#define SHIM_VECTORCALL_OFFSET ((size_t)1 << (8 * sizeof(size_t) - 1))

/* Resolve the table (once; under shim_lock, after shim_ensure_python). 1 if usable. */
static int shim_py_resolve(void)
{
    if (shim_py_state) return shim_py_state > 0;
    struct { void **slot; const char *name; } table[] = {
        {(void **)&shim_py.GILState_Ensure, "GILState_Ensure"},
        {(void **)&shim_py.GILState_Release, "GILState_Release"},
        {(void **)&shim_py.IncRef, "_IncRef"},
        {(void **)&shim_py.DecRef, "_DecRef"},
        {(void **)&shim_py.List_New, "List_New"},
        {(void **)&shim_py.List_SetItem, "List_SetItem"},
        {(void **)&shim_py.List_GetItem, "List_GetItem"},
        {(void **)&shim_py.List_Size, "List_Size"},
        {(void **)&shim_py.List_SetSlice, "List_SetSlice"},
        {(void **)&shim_py.List_Append, "List_Append"},
        {(void **)&shim_py.Long_FromUnsignedLong, "Long_FromUnsignedLong"},
        {(void **)&shim_py.Long_AsUnsignedLongLong, "Long_AsUnsignedLongLong"},
        {(void **)&shim_py.Unicode_FromString, "Unicode_FromString"},
        {(void **)&shim_py.Long_AsLong, "Long_AsLong"},
        {(void **)&shim_py.Float_FromDouble, "Float_FromDouble"},
        {(void **)&shim_py.Float_AsDouble, "Float_AsDouble"},
        {(void **)&shim_py.Object_GetAttrString, "Object_GetAttrString"},
        {(void **)&shim_py.Object_GetAttr, "Object_GetAttr"},
        {(void **)&shim_py.Object_IsTrue, "Object_IsTrue"},
        {(void **)&shim_py.Object_Str, "Object_Str"},
        {(void **)&shim_py.Object_Vectorcall, "Object_Vectorcall"},
        {(void **)&shim_py.Unicode_AsUTF8, "Unicode_AsUTF8"},
        {(void **)&shim_py.Unicode_InternFromString, "Unicode_InternFromString"},
        {(void **)&shim_py.Err_Occurred, "Err_Occurred"},
        {(void **)&shim_py.Err_Fetch, "Err_Fetch"},
        {(void **)&shim_py.Err_Clear, "Err_Clear"},
        {(void **)&shim_py.Sys_GetObject, "Sys_GetObject"},
        {(void **)&shim_py.Sys_SetObject, "Sys_SetObject"},
        {(void **)&shim_py.Dict_New, "Dict_New"},
        {(void **)&shim_py.Dict_SetItem, "Dict_SetItem"},
        {(void **)&shim_py.Dict_GetItem, "Dict_GetItem"},
        {(void **)&shim_py.Dict_DelItem, "Dict_DelItem"},
        {(void **)&shim_py.Thread_get_thread_ident, "Thread_get_thread_ident"},
        {(void **)&shim_py.Import_ImportModule, "Import_ImportModule"},
        {(void **)&shim_py.List_Insert, "List_Insert"},
        {(void **)&shim_py.Unicode_DecodeFSDefault, "Unicode_DecodeFSDefault"},
        {(void **)&shim_py.Err_NormalizeException, "Err_NormalizeException"},
        {(void **)&shim_py.Dict_GetItemString, "Dict_GetItemString"},
    };
    for (size_t i = 0; i < sizeof table / sizeof table[0]; i++) {
        /* the names are spelled without their "Py" here: the shim's file names none of
         * the C API (fmus/native tells pythonfmu's library from the shim by that) */
        char name[64];
        snprintf(name, sizeof name, "Py%s", table[i].name);
        *table[i].slot = dlsym(RTLD_DEFAULT, name);
        if (!*table[i].slot) {
            shim_py_state = -1;
            return 0;
        }
    }
    shim_py_state = 1;
    return 1;
}

#endif /* ODIN_SHIM_PYTHON_H */
