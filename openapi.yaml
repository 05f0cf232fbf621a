openapi: 3.1.0
info:
  title: HBIM Symmetry
  description: 'Symmetry analysis of polygonal towers from point clouds: upload a cloud, follow the job,
    download report.json, model.ifc, scene.usda and scene.usdz.'
  version: 0.1.0
paths:
  /v1/jobs:
    post:
      summary: Submit
      description: 'Upload a cloud and queue its analysis. The upload is streamed to disk, size-limited,

        hashed and its format sniffed; the job exists (durably) before this answers 202.

        429 when the key has its uploads in flight or its active jobs already; 507 when the

        server''s disk is nearly full.'
      operationId: submit_v1_jobs_post
      security:
      - HTTPBearer: []
      responses:
        '202':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobOut'
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Bad Request
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unauthorized
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Not Found
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unprocessable Entity
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Too Many Requests
        '408':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Request Timeout
        '413':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Request Entity Too Large
        '415':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unsupported Media Type
        '507':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Insufficient Storage
      requestBody:
        required: true
        content:
          multipart/form-data:
            schema:
              type: object
              required:
              - file
              properties:
                file:
                  type: string
                  format: binary
                  description: the point cloud
                params:
                  type: string
                  description: JSON object of JobParams
    get:
      summary: List Jobs
      description: The caller's jobs, newest first.
      operationId: list_jobs_v1_jobs_get
      security:
      - HTTPBearer: []
      parameters:
      - name: limit
        in: query
        required: false
        schema:
          type: integer
          maximum: 200
          minimum: 1
          default: 50
          title: Limit
      - name: offset
        in: query
        required: false
        schema:
          type: integer
          maximum: 1000000000
          minimum: 0
          default: 0
          title: Offset
      - name: status
        in: query
        required: false
        schema:
          anyOf:
          - enum:
            - queued
            - running
            - succeeded
            - failed
            - cancelled
            type: string
          - type: 'null'
          title: Status
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobList'
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Bad Request
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unauthorized
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Not Found
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unprocessable Entity
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Too Many Requests
  /v1/jobs/{job_id}:
    get:
      summary: Get Job
      operationId: get_job_v1_jobs__job_id__get
      security:
      - HTTPBearer: []
      parameters:
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          title: Job Id
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobOut'
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Bad Request
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unauthorized
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Not Found
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unprocessable Entity
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Too Many Requests
    delete:
      summary: Delete Job
      description: Cancel the job (stopping its worker) and delete it with its files.
      operationId: delete_job_v1_jobs__job_id__delete
      security:
      - HTTPBearer: []
      parameters:
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          title: Job Id
      responses:
        '204':
          description: Successful Response
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Bad Request
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unauthorized
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Not Found
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unprocessable Entity
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Too Many Requests
  /v1/jobs/{job_id}/events:
    get:
      summary: Events
      description: 'The job''s status as server-sent events (event: status), until it ends. 429 when the

        key already holds its streams open.'
      operationId: events_v1_jobs__job_id__events_get
      security:
      - HTTPBearer: []
      parameters:
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          title: Job Id
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema: {}
            text/event-stream: {}
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Bad Request
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unauthorized
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Not Found
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unprocessable Entity
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Too Many Requests
  /v1/jobs/{job_id}/artifacts:
    get:
      summary: Artifacts
      operationId: artifacts_v1_jobs__job_id__artifacts_get
      security:
      - HTTPBearer: []
      parameters:
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          title: Job Id
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ArtifactList'
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Bad Request
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unauthorized
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Not Found
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unprocessable Entity
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Too Many Requests
  /v1/jobs/{job_id}/artifacts/{name}:
    get:
      summary: Artifact
      description: 'One artifact: ETag and If-None-Match (weak comparison, ``*``: 304), Range (206; an

        invalid range is ignored, an unsatisfiable one is 416), cacheable (immutable).'
      operationId: artifact_v1_jobs__job_id__artifacts__name__get
      security:
      - HTTPBearer: []
      parameters:
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          title: Job Id
      - name: name
        in: path
        required: true
        schema:
          type: string
          title: Name
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema: {}
            application/octet-stream: {}
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Bad Request
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unauthorized
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Not Found
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unprocessable Entity
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Too Many Requests
        '416':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Requested Range Not Satisfiable
        '206':
          description: Partial Content
        '304':
          description: Not Modified
  /v1/jobs/{job_id}/viewer:
    get:
      summary: Job Viewer
      description: 'The job''s model.ifc in an offline web IFC viewer (walls coloured by a chosen property,

        a click shows an element''s properties and sigmas). 404 until the job has a model.'
      operationId: job_viewer_v1_jobs__job_id__viewer_get
      security:
      - HTTPBearer: []
      parameters:
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          title: Job Id
      responses:
        '200':
          description: Successful Response
          content:
            text/html:
              schema:
                type: string
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            text/html:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Bad Request
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            text/html:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unauthorized
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            text/html:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Not Found
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            text/html:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unprocessable Entity
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            text/html:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Too Many Requests
  /v1/health:
    get:
      summary: Health
      operationId: health_v1_health_get
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                additionalProperties: true
                type: object
                title: Response Health V1 Health Get
  /v1/ready:
    get:
      summary: Ready
      description: Ready when the job store and the queue answer.
      operationId: ready_v1_ready_get
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema: {}
        '503':
          description: Service Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
  /metrics:
    get:
      summary: Metrics
      description: 'Prometheus text: jobs by status, queue depth, job durations (a key is needed unless

        HBIM_PUBLIC_METRICS is set).'
      operationId: metrics_metrics_get
      responses:
        '200':
          description: Successful Response
          content:
            text/plain:
              schema:
                type: string
        '401':
          description: Unauthorized
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            text/plain:
              schema:
                $ref: '#/components/schemas/ProblemOut'
        '429':
          description: Too Many Requests
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            text/plain:
              schema:
                $ref: '#/components/schemas/ProblemOut'
      security:
      - HTTPBearer: []
components:
  schemas:
    ArtifactList:
      properties:
        items:
          items:
            $ref: '#/components/schemas/ArtifactOut'
          type: array
          title: Items
      type: object
      required:
      - items
      title: ArtifactList
    ArtifactOut:
      properties:
        name:
          type: string
          title: Name
        size:
          type: integer
          title: Size
        media_type:
          type: string
          title: Media Type
        url:
          type: string
          title: Url
      type: object
      required:
      - name
      - size
      - media_type
      - url
      title: ArtifactOut
    JobError:
      properties:
        code:
          type: string
          title: Code
        message:
          type: string
          title: Message
      type: object
      required:
      - code
      - message
      title: JobError
    JobList:
      properties:
        items:
          items:
            $ref: '#/components/schemas/JobOut'
          type: array
          title: Items
        total:
          type: integer
          title: Total
        limit:
          type: integer
          title: Limit
        offset:
          type: integer
          title: Offset
      type: object
      required:
      - items
      - total
      - limit
      - offset
      title: JobList
    JobOut:
      properties:
        id:
          type: string
          title: Id
        status:
          type: string
          enum:
          - queued
          - running
          - succeeded
          - failed
          - cancelled
          title: Status
        progress:
          type: number
          title: Progress
        stage:
          anyOf:
          - type: string
          - type: 'null'
          title: Stage
        created_at:
          type: number
          title: Created At
        started_at:
          anyOf:
          - type: number
          - type: 'null'
          title: Started At
        finished_at:
          anyOf:
          - type: number
          - type: 'null'
          title: Finished At
        attempts:
          type: integer
          title: Attempts
        filename:
          type: string
          title: Filename
        input_size:
          type: integer
          title: Input Size
        input_sha256:
          type: string
          title: Input Sha256
        input_format:
          type: string
          title: Input Format
        params:
          additionalProperties: true
          type: object
          title: Params
        error:
          anyOf:
          - $ref: '#/components/schemas/JobError'
          - type: 'null'
        artifacts:
          items:
            type: string
          type: array
          title: Artifacts
        peak_rss_mb:
          anyOf:
          - type: number
          - type: 'null'
          title: Peak Rss Mb
          description: peak resident memory of the last run's analysis process (MB)
      type: object
      required:
      - id
      - status
      - progress
      - created_at
      - attempts
      - filename
      - input_size
      - input_sha256
      - input_format
      - params
      - artifacts
      title: JobOut
    ProblemOut:
      properties:
        type:
          type: string
          title: Type
        title:
          type: string
          title: Title
        status:
          type: integer
          title: Status
        detail:
          type: string
          title: Detail
        code:
          type: string
          title: Code
        instance:
          anyOf:
          - type: string
          - type: 'null'
          title: Instance
      type: object
      required:
      - type
      - title
      - status
      - detail
      - code
      title: ProblemOut
  securitySchemes:
    HTTPBearer:
      type: http
      description: API key from HBIM_API_KEYS (none when the server runs open)
      scheme: bearer
