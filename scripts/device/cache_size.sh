# On the GPU machine, at the end of paper.sh / sweep.sh: the size of the JAX compile cache this machine
# wrote (JAX_COMPILATION_CACHE_DIR, /tmp/jaxcache: lost with the machine), to decide whether carrying it
# per card type fits the 64 MiB carry limit (issue 38).
echo "jax cache: $(du -sh /tmp/jaxcache 2>/dev/null | cut -f1) in $(ls /tmp/jaxcache 2>/dev/null | wc -l) files; largest:"
ls -lS /tmp/jaxcache 2>/dev/null | sed -n 2,4p
