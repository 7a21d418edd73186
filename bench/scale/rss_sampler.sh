#!/bin/bash
# rss_sampler.sh PID OUTFILE: the largest VmRSS, RssAnon (heap) and RssFile (file-backed pages,
# e.g. the LMDB map) of PID, sampled every second while it runs, written to OUTFILE.
p=$1; out=$2; ma=0; mf=0; mr=0
while [ -r /proc/$p/status ]; do
  read -r r a f < <(awk '/^VmRSS/{r=$2}/^RssAnon/{a=$2}/^RssFile/{f=$2}END{print r+0, a+0, f+0}' /proc/$p/status 2>/dev/null)
  [ "${r:-0}" -gt $mr ] && mr=$r; [ "${a:-0}" -gt $ma ] && ma=$a; [ "${f:-0}" -gt $mf ] && mf=$f
  echo "max_rss_kb=$mr max_anon_kb=$ma max_file_kb=$mf" > "$out"
  sleep 1
done
