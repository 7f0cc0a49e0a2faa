/*
 * The FMI 2.0 logger callback is C-variadic (printf-style). Rust cannot define variadic
 * functions on stable, so this shim formats the message with vsnprintf and hands the finished
 * string to a non-variadic Rust function. That function is not linked by name: the
 * componentEnvironment the importer passes to fmi2Instantiate points to a per-instance object
 * whose first field is the Rust sink, so there is no global state and no link-order cycle.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

typedef void (*cradle_log_sink)(void *env, const char *instance_name, int status,
                                const char *category, const char *message);

/* Layout of the head of the Rust `LogEnv` (#[repr(C)], sink first). */
typedef struct {
    cradle_log_sink sink;
} cradle_log_env_head;

void cradle_fmi2_logger(void *env, const char *instance_name, int status,
                        const char *category, const char *message, ...) {
    if (env == NULL) {
        return;
    }
    cradle_log_sink sink = ((cradle_log_env_head *)env)->sink;
    if (message == NULL) {
        sink(env, instance_name, status, category, "");
        return;
    }
    char small[1024];
    va_list args;
    va_start(args, message);
    int n = vsnprintf(small, sizeof small, message, args);
    va_end(args);
    if (n < 0) {
        /* An encoding error: forward the unformatted text rather than nothing. */
        sink(env, instance_name, status, category, message);
        return;
    }
    if ((size_t)n < sizeof small) {
        sink(env, instance_name, status, category, small);
        return;
    }
    char *big = malloc((size_t)n + 1);
    if (big == NULL) {
        sink(env, instance_name, status, category, small); /* truncated, but something */
        return;
    }
    va_start(args, message);
    vsnprintf(big, (size_t)n + 1, message, args);
    va_end(args);
    sink(env, instance_name, status, category, big);
    free(big);
}
