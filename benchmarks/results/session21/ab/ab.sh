# base21: a worktree of 17b85b4 (git worktree add /tmp/base21 17b85b4); the other: this tree
cd /tmp
for rep in 1 2 3 4 5; do
  for row in video fast dry; do
    for tree in base21 fullrun21; do
      src=/tmp/$tree/src; [ $tree = fullrun21 ] && src=/work/main/src
      v=$(PYTHONPATH=$src /work/main/.venv/bin/python /tmp/ab_drv.py $row 2>/dev/null | tail -1)
      echo "$row $tree $v"
    done
  done
done
