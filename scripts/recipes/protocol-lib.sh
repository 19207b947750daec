# Sourced by scripts/recipes/protocol-data.sh and scripts/studies/diagnose-synth.sh: the 7-Scenes raw trees their
# runs train and test on, built from rendered rooms and frame folders by symlinks; and by the
# dev-split studies (resolution-study.sh, rotation-study.sh, walks-study.sh) for reading eval's
# tables and averaging a run's epochs.

# SYNTH_DIR's rooms (`glass synth` output) as a 7-Scenes raw tree RAW: walk 3 of each room is
# its test sequence, every other walk trains as a scene of its own (`<room>` walk 1, `<room>-w2`
# walk 2, and with more walks rendered `<room>-w4`, `<room>-w5`, ...).
walks_raw() { # SYNTH_DIR RAW
    local raw="$2" room name scene seq walk
    for room in "$1"/synth-*/; do
        room="${room%/}"
        name="$(basename "$room")"
        for seq in "$room"/seq-*; do
            walk=$((10#${seq##*seq-}))
            [ "$walk" -eq 3 ] && continue
            scene="$name"
            [ "$walk" -eq 1 ] || scene="$name-w$walk"
            mkdir -p "$raw/$scene"
            cp "$room/camera-intrinsics.txt" "$raw/$scene/"
            printf 'sequence1\n' > "$raw/$scene/TrainSplit.txt"
            : > "$raw/$scene/TestSplit.txt"
            ln -sfn "$(realpath "$seq")" "$raw/$scene/seq-01"
        done
        ln -sfn "$(realpath "$room/seq-03")" "$raw/$name/seq-03"
        printf 'sequence3\n' > "$raw/$name/TestSplit.txt"
    done
}

# The frames of one track (FRAME_DIR..., 7-Scenes `frame-NNNNNN.*` names) as the raw scene
# SCENE_DIR with the camera INTRINSICS file and two training sequences: frames below CUT as
# sequence 1, the rest as sequence 2 (`glass prepare` makes the highest-numbered training
# sequence the val split).
split_track() { # CUT SCENE_DIR INTRINSICS FRAME_DIR...
    local cut="$1" scene="$2" dir f n seq
    mkdir -p "$scene/seq-01" "$scene/seq-02"
    cp "$3" "$scene/camera-intrinsics.txt"
    shift 3
    for dir in "$@"; do
        for f in "$dir"/frame-*; do
            n=$((10#$(basename "$f" | cut -c7-12)))
            if [ "$n" -lt "$cut" ]; then seq=seq-01; else seq=seq-02; fi
            ln -sfn "$(realpath "$f")" "$scene/$seq/$(basename "$f")"
        done
    done
    printf 'sequence1\nsequence2\n' > "$scene/TrainSplit.txt"
    : > "$scene/TestSplit.txt"
}

# The Mean column of the row of a `glass eval` report (its printed table, REPORT) whose name
# matches NAME (a grep -E pattern), e.g. report_mean out.txt 'Registration Recall'.
report_mean() { # REPORT NAME
    grep -E "$2" "$1" | awk -F'|' '{print $(NF-1)}' | tr -d ' '
}

# The mean of the weights of the epochs named by the RUN:FIRST-LAST spans (the epoch files
# WORK/RUN/epoch-NNN.safetensors, inclusive ranges, each span its own run) written to OUT with
# `glass average` (the binary GLASS); an OUT already there is kept. Fails, writing nothing, while
# a named epoch is missing (a run not that far yet), so callers skip that mean.
average_epochs() { # GLASS WORK OUT RUN:FIRST-LAST...
    local glass="$1" work="$2" out="$3" files=() span run range e
    shift 3
    for span in "$@"; do
        run="${span%%:*}" range="${span#*:}"
        for e in $(seq "${range%-*}" "${range#*-}"); do
            files+=("$work/$run/$(printf 'epoch-%03d.safetensors' "$e")")
            [ -f "${files[-1]}" ] || return 1
        done
    done
    [ -f "$out" ] || "$glass" average "${files[@]}" --out "$out"
}
