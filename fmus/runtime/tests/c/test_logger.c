/* A real variadic FMI 2.0 logger for the runtime's tests: formats with vsnprintf, exactly as
 * a C master would, and hands the finished message to a Rust sink through the environment.
 * If the runtime ever passed user text as the format, a '%' in a message would show here. */
#include <stdarg.h>
#include <stdio.h>

typedef void (*cradle_sink)(void *user, const char *instance, int status, const char *category,
                            const char *message);

struct cradle_test_env {
    cradle_sink sink;
    void *user;
};

void cradle_test_logger(void *env, const char *instance, int status, const char *category,
                        const char *fmt, ...) {
    char buf[8192];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    struct cradle_test_env *e = env;
    e->sink(e->user, instance, status, category, buf);
}
