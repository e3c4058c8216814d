# Free space: nothing for the slave to touch (tracking tests, benchmarks).
name: empty
description: free space, no obstacles
